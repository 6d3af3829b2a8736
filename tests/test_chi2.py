"""χ² quantiles (insgnss_cli.chi2) against scipy's (cephes chdtri), the implementation they replace."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import chdtri

from insgnss_cli.chi2 import chi2_isf, chi2_ppf, gamma_tails

DOFS = [1, 2, 3, 4, 5, 6, 9, 12, 20, 33, 60, 100, 1000, 30_000, 540_000]
UPPER = [1e-12, 1e-9, 1e-6, 1e-3, 0.0005, 0.025, 0.2, 0.5, 0.8, 0.975, 0.9995, 1 - 1e-6]


@pytest.mark.parametrize("dof", DOFS)
def test_quantiles_equal_scipy(dof):
    p = np.array(UPPER)
    np.testing.assert_allclose(chi2_isf(p, dof), chdtri(dof, p), rtol=1e-10)
    np.testing.assert_allclose(chi2_ppf(p, dof), chdtri(dof, 1.0 - p), rtol=1e-9)


def test_quantile_is_the_inverse_of_the_tail_and_broadcasts():
    k = np.arange(1, 41)
    x = chi2_isf(1e-3, k)
    assert x.shape == (40,) and np.all(np.diff(x) > 0)
    for ki, xi in zip(k, x, strict=True):
        assert gamma_tails(ki / 2.0, xi / 2.0)[1] == pytest.approx(1e-3, rel=1e-10)
    assert chi2_isf(0.0, 3) == np.inf and chi2_isf(1.0, 3) == 0.0 and np.isnan(chi2_isf(0.5, 0))
