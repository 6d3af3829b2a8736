"""Carrier-phase relative positioning (RTK/PPK): double differences, a baseline + ambiguity EKF,
integer ambiguity resolution by LAMBDA, cycle-slip detection; ``engine.run_rtk`` is the entry point."""
