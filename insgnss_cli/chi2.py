"""χ² quantiles (gates, NEES intervals, FDE thresholds) from ``scipy.special``.

``scipy.stats`` would do the same but costs ~60 MB of resident memory on import, a tenth of the
memory budget of a 1-hour run; ``scipy.special.chdtri(k, p)`` is the inverse survival function
it wraps.
"""

from __future__ import annotations

import numpy as np
from scipy.special import chdtri


def chi2_isf(p: float | np.ndarray, dof: float | np.ndarray) -> np.ndarray:
    """x with P(χ²(dof) > x) = p."""
    return chdtri(dof, p)


def chi2_ppf(q: float | np.ndarray, dof: float | np.ndarray) -> np.ndarray:
    """x with P(χ²(dof) ≤ x) = q."""
    return chdtri(dof, 1.0 - np.asarray(q, dtype=float))
