"""Smoother nodes without a measurement: epochs inside long gaps (outages) where the smoothed
correction is evaluated (docs/smoothing.md)."""

from __future__ import annotations

import numpy as np

from insgnss_cli.estimation.measurements.epoch import Epoch


def grid_nodes(epochs: list[Epoch], t_start: float, interval_s: float) -> list[Epoch]:
    """Smoother grid nodes (epochs without a measurement) every ``interval_s`` inside longer gaps
    between measurement epochs (outages), so the smoothed correction is evaluated there."""
    times = np.array([t_start] + [e.t for e in epochs if e.t > t_start])
    nodes = []
    for a, b in zip(times[:-1], times[1:], strict=True):
        if b - a > interval_s:
            nodes += [Epoch(float(tn), _no_measurement, -1) for tn in np.arange(a + interval_s, b - 0.5 * interval_s,
                                                                                interval_s)]
    return sorted(epochs + nodes, key=lambda e: e.t)


def _no_measurement(nav, omega_b, clock, sens=None, f_b=None):
    return None
