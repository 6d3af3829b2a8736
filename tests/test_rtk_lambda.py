"""LAMBDA (gnss/rtk/lambda_ils.py) against published worked examples and brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from insgnss_cli.gnss.rtk.lambda_ils import bootstrap_success_rate, decorrelate, lambda_ils, ltdl

# de Jonge & Tiberius (1996), The LAMBDA method for integer ambiguity estimation: implementation
# aspects, LGR-Series 12, Delft, §3.8 example (also Teunissen's 1995 J. Geodesy paper)
Q_DJT = np.array([[6.290, 5.978, 0.544], [5.978, 6.292, 2.340], [0.544, 2.340, 6.288]])
A_DJT = np.array([5.45, 3.10, 2.97])
QZ_DJT = np.array([[4.476, 0.334, 0.230], [0.334, 1.146, 0.082], [0.230, 0.082, 0.626]])  # published, 3 decimals

# RTKLIB 2.4.2 test/utest/t_lambda.c, utest1: float vector, Q, the two best integer vectors, squared norms
A_RTKLIB = np.array([1585184.171, -6716599.430, 3915742.905, 7627233.455, 9565990.879, 989457273.200])
Q_RTKLIB = np.full((6, 6), 0.112202)
Q_RTKLIB[np.diag_indices(6)] = 0.227134
Q_RTKLIB[5, :] = Q_RTKLIB[:, 5] = 0.103473
Q_RTKLIB[5, 5] = 0.434339
F_RTKLIB = np.array([[1585184, -6716599, 3915743, 7627234, 9565991, 989457273],
                     [1585184, -6716600, 3915743, 7627233, 9565991, 989457273]], dtype=float)
S_RTKLIB = np.array([3.507984, 3.708456])


def _brute_force(a: np.ndarray, Q: np.ndarray, radius: int = 3) -> list[tuple[float, tuple[int, ...]]]:
    """Every integer vector within ±radius of round(â), sorted by (â − a)ᵀQ⁻¹(â − a)."""
    qi = np.linalg.inv(Q)
    center = np.round(a).astype(int)
    out = []
    for d in itertools.product(range(-radius, radius + 1), repeat=len(a)):
        c = center + np.array(d)
        r = a - c
        out.append((float(r @ qi @ r), tuple(int(x) for x in c)))
    return sorted(out)


def test_published_example_decorrelation_and_solution():
    res = lambda_ils(A_DJT, Q_DJT)
    Z = res.Z
    np.testing.assert_allclose(Z.T @ Q_DJT @ Z, QZ_DJT, atol=6e-4)  # the published decorrelated matrix
    assert np.allclose(Z, np.round(Z)) and abs(round(np.linalg.det(Z))) == 1  # integer, unimodular
    np.testing.assert_array_equal(res.candidates[0], [5, 3, 4])  # the published integer solution
    best = _brute_force(A_DJT, Q_DJT)
    np.testing.assert_array_equal(res.candidates[1], best[1][1])
    np.testing.assert_allclose(res.sqnorm, [best[0][0], best[1][0]], rtol=1e-10)
    assert res.ratio == pytest.approx(best[1][0] / best[0][0], rel=1e-10)
    L, D = res.L, res.D
    np.testing.assert_allclose(L.T @ np.diag(D) @ L, Z.T @ Q_DJT @ Z, atol=1e-12)


def test_rtklib_unit_test_vectors():
    res = lambda_ils(A_RTKLIB, Q_RTKLIB)
    np.testing.assert_array_equal(res.candidates, F_RTKLIB)
    np.testing.assert_allclose(res.sqnorm, S_RTKLIB, atol=1e-4)


@pytest.mark.parametrize("seed", range(6))
def test_random_cases_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 3 + seed % 2
    A = rng.normal(size=(n, n))
    Q = A @ A.T * 0.3 + np.eye(n) * 0.02  # correlated, like float DD ambiguities
    a = rng.uniform(-20, 20, n)
    res = lambda_ils(a, Q)
    best = _brute_force(a, Q, radius=4)
    np.testing.assert_array_equal(res.candidates[0], best[0][1])
    np.testing.assert_array_equal(res.candidates[1], best[1][1])
    np.testing.assert_allclose(res.sqnorm, [best[0][0], best[1][0]], rtol=1e-9)


def test_ltdl_factor_and_refusal():
    L, D = ltdl(Q_DJT)
    np.testing.assert_allclose(L.T @ np.diag(D) @ L, Q_DJT, atol=1e-12)
    assert np.allclose(np.diag(L), 1.0) and np.allclose(np.triu(L, 1), 0.0)
    with pytest.raises(np.linalg.LinAlgError):
        ltdl(np.array([[1.0, 2.0], [2.0, 1.0]]))


def test_decorrelation_lowers_conditional_variances_product_stays():
    Z, L, D = decorrelate(Q_DJT)
    # det Q = Π D is invariant; the decorrelated conditional variances are more even
    assert np.prod(D) == pytest.approx(np.linalg.det(Q_DJT), rel=1e-9)
    _, D0 = ltdl(Q_DJT)
    assert D.max() / D.min() < D0.max() / D0.min()


def test_bootstrap_success_rate_one_dimension():
    # one ambiguity of σ: P = 2Φ(1/(2σ)) − 1; σ = 0.25 → 2Φ(2) − 1
    assert bootstrap_success_rate(np.array([0.25**2])) == pytest.approx(math.erf(2 / math.sqrt(2)), rel=1e-12)
    assert bootstrap_success_rate(np.array([0.25**2, 0.1**2])) < bootstrap_success_rate(np.array([0.25**2]))
