"""What the carrier-phase updates did (``rtk``, ``tdcp``): the per-epoch status behind solution.h5
``carrier_status`` and report.json ``carrier``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

FIXED, FLOAT, NONE = 1, 2, 0  # carrier_status codes (RTKLIB's Q for fixed and float)


@dataclass
class CarrierLog:
    """What the carrier updates did, per epoch (report.json carrier, solution.h5 carrier_status)."""

    t: list[float] = field(default_factory=list)
    status: list[int] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)  # of the last AR attempt (NaN: none)
    slips: dict[str, int] = field(default_factory=dict)
    resets: int = 0  # ambiguity (re)starts

    def add(self, t: float, status: int, ratio: float = float("nan")) -> None:
        self.t.append(float(t))
        self.status.append(int(status))
        self.ratio.append(float(ratio))

    def count(self, key: str, n: int = 1) -> None:
        self.slips[key] = self.slips.get(key, 0) + int(n)


def carrier_summary(log: CarrierLog, mode: str, windows: Sequence[tuple[float, float]], t0: float) -> dict:
    """report.json ``carrier``: epoch fractions, slips, re-fix after each outage window, ratios."""
    st = np.asarray(log.status, dtype=int)
    t = np.asarray(log.t, dtype=float)
    n = max(len(st), 1)
    refix_s, refix_epochs = [], []
    for _, b in windows:
        after = np.flatnonzero(t >= b)
        fixed = after[st[after] == FIXED] if len(after) else after
        if not len(fixed):
            refix_s.append(None)
            refix_epochs.append(None)
        else:
            refix_s.append(round(float(t[fixed[0]] - b), 3))
            refix_epochs.append(int(np.searchsorted(after, fixed[0])) + 1)  # 1 = the first epoch after
    r = np.asarray(log.ratio, dtype=float)
    r = r[np.isfinite(r)]
    done = [e for e in refix_epochs if e is not None]
    return {"mode": mode, "epochs": int(len(st)), "fixed_fraction": float((st == FIXED).sum() / n),
            "float_fraction": float((st == FLOAT).sum() / n), "none_fraction": float((st == NONE).sum() / n),
            "fixed_epochs": int((st == FIXED).sum()), "float_epochs": int((st == FLOAT).sum()),
            "slips": dict(log.slips), "ambiguity_resets": int(log.resets),
            "outage_windows_s": [[a - t0, b - t0] for a, b in windows], "refix_s": refix_s,
            "refix_epochs": refix_epochs, "refix_median_epochs": float(np.median(done)) if done else None,
            "ratio": {"median": float(np.median(r)), "min": float(r.min()), "max": float(r.max())} if len(r)
            else {}}
