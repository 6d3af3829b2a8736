"""Encoders: trial data back into the public formats (RINEX 3.04)."""
