"""What the filter loop consumes: measurement epochs, each a time and a model that the loop calls with
the predicted state (docs/architecture.md). The builders in this package make them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# model(nav, ω̂_ib^b, clock, sens, f̂_ib^b) -> (z, H, R, kinds) or None; ``clock`` = [c·dt_r, c·ḋt_r] (TC),
# may be adjusted; ``sens`` the state's sensor/parameter vector (estimated lever arm, time offset,
# mounting: states.py), f̂_ib^b the compensated specific force (mean of the last loop.F_MEAN_S)
Model = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                 "tuple[np.ndarray, np.ndarray, np.ndarray, list[str]] | None"]


@dataclass
class Epoch:
    """A measurement epoch: its time, the model, and the satellite PRNs of its rows (TC) or −1."""

    t: float
    model: Model
    n_sats: int = 0
    per_row_gate: bool = False  # gate each row (satellite) on its own instead of the whole vector
    # the model's H has columns for the run's appended states too (estimation.appended: [INS | active])
    appended: bool = False
    # after(nav, sens, P, ω̂_ib^b, f̂_ib^b, apply) once the epoch's update is done (ambiguity resolution,
    # cloning): ``apply(z, H, R, kinds)`` makes one more joint update without gate (fix-and-hold) and
    # returns the INS correction it fed back (None if none)
    after: Callable | None = None


def merge(*groups: list[Epoch]) -> list[Epoch]:
    """Epochs of several builders in time order (stable: equal times keep the builders' order)."""
    return sorted([e for g in groups for e in g], key=lambda e: e.t)
