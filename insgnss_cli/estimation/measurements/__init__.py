"""Measurement models and the builders of the epochs the filter loop consumes (docs/architecture.md).

One module per kind: ``lc`` (GNSS position/velocity), ``tc`` (pseudorange and range rate per
satellite), ``nhc`` (non-holonomic constraint), ``zupt`` (standstill), ``nodes`` (smoother nodes
without a measurement); ``antenna`` moves the INS state to the GNSS antenna for every GNSS kind and
``epoch`` defines what a builder returns. Carrier phase (RTK double differences, TDCP) goes here as
one more module of the same shape.
"""
