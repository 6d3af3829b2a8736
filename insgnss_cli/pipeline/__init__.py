"""``run(config) -> Results``: one ``process`` run as stages in data-flow order (docs/architecture.md).

inputs (trial, IMU in the body frame) → observations (systems, signals, SPP) → gnss (LC solutions or
TC observation epochs) → reference → epochs (GNSS, constraints, smoother nodes) → the filter loop
(estimation/loop.py) → solution (columns, smoothing) → results (run folder, evaluation, report).
The sequence itself is :func:`runner.run`.
"""

from insgnss_cli.pipeline.runner import run

__all__ = ["run"]
