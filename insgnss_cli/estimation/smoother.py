"""Fixed-interval smoothing of the closed-loop error-state filter (RTS for the EKF, URTS for the UKF).

The forward filter leaves at every *node* — each measurement epoch, plus grid nodes inside long
gaps (outages) — what the backward pass needs, and nothing at the IMU rate:

* the nominal state after the epoch (``nav``, ``sens``, receiver ``clock``),
* P⁻ (before the update) and P⁺ (after), the update's correction dx (zero when rejected),
* the smoother gain of the interval that ends at the node, G_{k} = C_{k,k+1} (P⁻_{k+1})⁻¹, where
  C is the cross-covariance of the errors at the two nodes:

  - EKF: C = P⁺_k Φᵀ_{k+1,k} with Φ accumulated by the compiled propagation (Rauch, Tung &
    Striebel 1965; Särkkä, *Bayesian Filtering and Smoothing*, 2013, eqs 8.2–8.3);
  - UKF: C = Σ Wc_i X_i (E_i − Ē)ᵀ of the same sigma points the forward UKF drew and mechanized
    (unscented RTS smoother, Särkkä 2008, "Unscented Rauch–Tung–Striebel smoother", IEEE TAC 53(3),
    eqs 13–15: D_{k+1} and G_k = D_{k+1} [P⁻_{k+1}]⁻¹), not the EKF's Φ.

Closed loop: the forward error estimate is zero after every feedback, so the smoothed error of
node k, relative to its posterior nominal, is (Särkkä 2013 eq. 8.3 with m_k = 0, m⁻_{k+1} = 0)

    δx^s_k = G_k (δx^s_{k+1} + dx_{k+1}),          P^s_k = P⁺_k + G_k (P^s_{k+1} − P⁻_{k+1}) G_kᵀ,

where δx^s_{k+1} + dx_{k+1} is node k+1's smoothed error relative to its *prior* nominal (the
feedback dx_{k+1} moved the nominal; corrections compose additively to first order). Terminal
condition δx^s_N = 0, P^s_N = P⁺_N: after the last node (an outage at the very end) the smoothed
solution is the forward one. Consider states (Schmidt–Kalman) take part in the recursion (zeroing
them inside it would drop the G[nav, consider] terms that balance the larger nav gains their
correlations bring, and over-correct), but their smoothed values are never fed back: the output
carries no scale-factor estimate, as the forward run.

Output rows between two nodes lie on the nominal path propagated from node k's posterior; their
correction is interpolated linearly in time between δx^s_k (left end) and the right end's
correction relative to the path arriving there (δx^s_{k+1} + dx_{k+1} + the UKF's predicted-mean
shift), and fed back with the filter's own feedback map; σ's interpolate P^s the same way. Grid
nodes every ``node_interval_s`` inside gaps keep the interpolation error small (a 30 s outage
whose smoothed correction bends by 7 m: ≲ 2 mm at 1 s spacing, f″h²/8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from insgnss_cli.estimation.ekf import feedback_into, spd_solve


class NodeStore:
    """Per-node arrays of the forward pass, one contiguous array per quantity sized for
    ``capacity`` nodes (the loop knows its epoch count; doubled if ever full), so the backward
    pass reads them without copies. float32 covariances: variances need no double precision; the
    backward pass computes in float64."""

    def __init__(self, n: int, estimated: np.ndarray | None = None, sens_width: int = 18,
                 capacity: int = 1024) -> None:
        self.n = n
        self.sens_width = sens_width
        self.estimated = estimated
        self.split = ConsiderSplit(~estimated) if estimated is not None else None
        self.count = 0
        self._arrays = self._allocate(max(1, capacity))

    def _allocate(self, size: int) -> dict[str, np.ndarray]:
        n = self.n
        return {
            "t": np.zeros(size), "nav": np.zeros((size, 10)), "sens": np.zeros((size, self.sens_width)),
            "clock": np.zeros((size, 2)), "dx": np.zeros((size, n)), "shift": np.zeros((size, n)),
            "P_prior": np.zeros((size, n, n), np.float32), "P_post": np.zeros((size, n, n), np.float32),
            "G": np.zeros((size, n, n), np.float32),
            "G0": np.zeros((size if self.estimated is not None else 1, n, n), np.float32),
        }  # fmt: skip

    def _slot(self) -> tuple[dict[str, np.ndarray], int]:
        size = len(self._arrays["t"])
        if self.count == size:  # full: double (zeros are not touched, so unused room costs no memory)
            grown = self._allocate(2 * size)
            for k, a in self._arrays.items():
                grown[k][: len(a)] = a
            self._arrays = grown
        self.count += 1
        return self._arrays, self.count - 1

    def add(self, t: float, P_prior: np.ndarray, cross: np.ndarray | None, shift: np.ndarray | None,
            P_post_prev: np.ndarray | None = None) -> None:
        """Open a node at ``t``: its prior covariance, the cross-covariance C with the previous node
        (None for the first node; ``P_post_prev`` is that node's P⁺) and the UKF's predicted-mean
        shift of the path arriving here."""
        c, i = self._slot()
        c["t"][i] = t
        c["P_prior"][i] = P_prior
        c["shift"][i] = 0.0 if shift is None else shift
        if cross is not None:  # gain of the interval ending here, stored with the previous node
            prev, j = self._at(self.count - 2)
            if self.split is None:
                prev["G"][j] = smoother_gain(cross, P_prior)
            else:
                prev["G"][j], prev["G0"][j] = consider_gains(cross, P_prior, P_post_prev, self.split)

    def close(self, P_post: np.ndarray, dx: np.ndarray | None, nav: np.ndarray, sens: np.ndarray,
              clock: np.ndarray) -> None:
        """Finish the open node after its update (dx = None: no correction was applied)."""
        c, i = self._at(self.count - 1)
        c["P_post"][i] = P_post
        c["dx"][i] = 0.0 if dx is None else dx
        c["nav"][i], c["sens"][i], c["clock"][i] = nav, sens, clock

    def _at(self, k: int) -> tuple[dict[str, np.ndarray], int]:
        return self._arrays, k

    def column(self, name: str) -> np.ndarray:
        """The first ``count`` rows of a quantity (a view)."""
        return self._arrays[name][: self.count]


def smoother_gain(cross: np.ndarray, P_prior_next: np.ndarray) -> np.ndarray:
    """G_k = C_{k,k+1} (P⁻_{k+1})⁻¹ (Särkkä 2013 eq. 8.2; URTS: Särkkä 2008 eq. 15), by a solve:
    G = (P⁻⁻¹ Cᵀ)ᵀ (P⁻ symmetric)."""
    return spd_solve(0.5 * (P_prior_next + P_prior_next.T), cross.T).T


class ConsiderSplit:
    """Index bookkeeping of the consider decomposition: the estimated states ``e`` first, then the
    consider states ``c`` (one permutation, then plain slices)."""

    def __init__(self, consider: np.ndarray) -> None:
        self.e, self.c = np.flatnonzero(~consider), np.flatnonzero(consider)
        k = len(self.e)
        # the index of each block, made once (the smoother takes blocks at every node): plain
        # slices (views) when the estimated states come first, as in every layout of states.py
        if np.array_equal(np.concatenate([self.e, self.c]), np.arange(len(consider))):
            self.ee, self.ec, self.ce, self.cc = ((slice(0, k), slice(0, k)), (slice(0, k), slice(k, None)),
                                                  (slice(k, None), slice(0, k)), (slice(k, None), slice(k, None)))
        else:
            self.ee, self.ec, self.ce, self.cc = (np.ix_(self.e, self.e), np.ix_(self.e, self.c),
                                                  np.ix_(self.c, self.e), np.ix_(self.c, self.c))

    def blocks(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P_ee, P_ec, P_cc) of P."""
        return P[self.ee], P[self.ec], P[self.cc]

    def split(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Consider decomposition P_ee = P0 + S P_cc Sᵀ with S = P_ec P_cc⁻¹ (the sensitivity of the
        estimated states' error to the consider parameters) and P0 the Schur complement (the part
        the consider parameters do not explain): (P0, S, P_cc)."""
        P_ee, P_ec, P_cc = self.blocks(P)
        S = spd_solve(P_cc, P_ec.T).T
        return P_ee - S @ P_ec.T, S, P_cc

    def embed(self, B_ee: np.ndarray, n: int) -> np.ndarray:
        """An n×n matrix with B_ee in the estimated rows/columns, zero elsewhere."""
        out = np.zeros((n, n))
        out[self.ee] = B_ee
        return out


def consider_gains(cross: np.ndarray, P_prior_next: np.ndarray, P_post: np.ndarray,
                   split: ConsiderSplit) -> tuple[np.ndarray, np.ndarray]:
    """Gains of a smoother that leaves the consider states out (zero rows and columns for them):

    * G_m = C_ee (P⁻_ee)⁻¹, the gain of the estimated states' marginal (it smooths the state and
      the sensitivity to the consider parameters);
    * G0 = P0⁺ Φ_eeᵀ (P0⁻)⁻¹, the RTS gain of the error part the consider parameters do not
      explain (:meth:`ConsiderSplit.split`), with Φ = Cᵀ P⁺⁻¹ (for the UKF its statistical
      linearization): it carries that part's covariance (:func:`rts_backward`).
    """
    n = cross.shape[0]
    ee = split.ee
    G_m = smoother_gain(cross[ee], P_prior_next[ee])
    phi_ee = spd_solve(P_post, cross).T[ee]
    P0_post = split.split(P_post)[0]
    P0_prior = split.split(P_prior_next)[0]
    G0 = smoother_gain(P0_post @ phi_ee.T, P0_prior)
    return split.embed(G_m, n), split.embed(G0, n)


def rts_backward(G: np.ndarray, P_prior: np.ndarray, P_post: np.ndarray, dx: np.ndarray,
                 consider: np.ndarray | None = None, G0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The backward recursion (module docstring; Särkkä 2013 eq. 8.3 in closed-loop form).

    ``G[k]`` is the gain of the interval (k, k+1); ``dx[k]`` the forward correction applied at node
    k. Returns δx^s (N, n) relative to each node's posterior nominal and P^s (N, n, n).

    With consider states (``consider`` True; gains of :func:`consider_gains`) the covariance is the
    consider smoother's: the part of the error the consider parameters do not explain follows the
    RTS recursion with its own gain, P0^s_k = P0⁺_k + G0 (P0^s_{k+1} − P0⁻_{k+1}) G0ᵀ, and the
    sensitivity to them is smoothed by the state's gain, S^s_k = S⁺_k + G (S^s_{k+1} − S⁻_{k+1}); then
    P^s_ee = P0^s + S^s P_cc S^sᵀ, P^s_ec = S^s P_cc (Bierman, *Factorization Methods for Discrete
    Sequential Estimation*, 1977, ch. VIII, consider covariance)."""
    N, n = dx.shape
    xs = np.zeros((N, n))
    Ps = np.zeros((N, n, n))
    if N == 0:
        return xs, Ps
    Ps[N - 1] = P_post[N - 1]
    split = ConsiderSplit(consider) if consider is not None and consider.any() else None
    if split is not None:
        P0s, Ss, _ = split.split(P_post[N - 1].astype(np.float64))
    for k in range(N - 2, -1, -1):
        g = G[k].astype(np.float64)
        xs[k] = g @ (xs[k + 1] + dx[k + 1])
        post = P_post[k].astype(np.float64)
        if split is None:
            p = post + g @ (Ps[k + 1] - P_prior[k + 1]) @ g.T
        else:
            g_ee, g0 = g[split.ee], G0[k][split.ee].astype(np.float64)
            P0_post, S_post, P_cc = split.split(post)
            P0_prior, S_prior, _ = split.split(P_prior[k + 1].astype(np.float64))
            Ss = S_post + g_ee @ (Ss - S_prior)
            P0s = P0_post + g0 @ (P0s - P0_prior) @ g0.T
            p = post.copy()
            SP = Ss @ P_cc
            p[split.ee] = P0s + SP @ Ss.T
            p[split.ec] = SP
            p[split.ce] = SP.T
        Ps[k] = 0.5 * (p + p.T)
    return xs, Ps


def sigma_cross_covariance(wm: np.ndarray, wc: np.ndarray, X: np.ndarray, E: np.ndarray) -> np.ndarray:
    """D = Σ Wc_i (X_i − X̄)(E_i − Ē)ᵀ of the sigma-point errors X drawn at node k and their
    propagated errors E at node k+1, means with the weights Wm (Särkkä 2008 eq. 14)."""
    return (wc[:, None] * (X - wm @ X)).T @ (E - wm @ E)


@njit(cache=True)
def correct_rows(t_out: np.ndarray, nav_out: np.ndarray, sens_out: np.ndarray, pdiag: np.ndarray,
                 pblk: np.ndarray, t_node: np.ndarray, left: np.ndarray, right: np.ndarray,
                 ps_diag: np.ndarray, ps_blk: np.ndarray, off: np.ndarray, sens_width: int) -> None:
    """Smooth the output rows in place: a row in (t_k, t_{k+1}] takes the correction interpolated
    linearly between ``left[k]`` and ``right[k+1]`` (fed back like the filter's own updates) and
    the interpolated smoothed covariance; rows after the last node keep the forward solution.
    The output rows keep the first 18 sensor values; the feedback works on a full-width copy."""
    n = left.shape[1]
    m = t_node.shape[0]
    dx = np.zeros(n)
    sens = np.zeros(sens_width)
    kept = sens_out.shape[1]
    j = 0
    for i in range(t_out.shape[0]):
        while j < m and t_node[j] < t_out[i]:
            j += 1
        if j == 0 or j == m:
            continue  # before the first node (not output) or after the last: smoothed = forward
        span = t_node[j] - t_node[j - 1]
        w = (t_out[i] - t_node[j - 1]) / span if span > 0.0 else 1.0
        for q in range(n):
            dx[q] = (1.0 - w) * left[j - 1, q] + w * right[j, q]
        sens[:kept] = sens_out[i]
        feedback_into(nav_out[i], sens, dx, off)
        sens_out[i] = sens[:kept]
        for q in range(pdiag.shape[1]):
            pdiag[i, q] = (1.0 - w) * ps_diag[j - 1, q] + w * ps_diag[j, q]
        for b in range(3):
            for r in range(3):
                for c in range(3):
                    pblk[i, b, r, c] = (1.0 - w) * ps_blk[j - 1, b, r, c] + w * ps_blk[j, b, r, c]


@dataclass
class Smoothed:
    """The smoothed corrections at the nodes and the smoothed receiver clock there."""

    t: np.ndarray
    xs: np.ndarray  # (N, n) δx^s relative to each node's posterior nominal
    Ps: np.ndarray  # (N, n, n)
    clock: np.ndarray  # (N, 3): t, c·dt_r, c·ḋt_r smoothed
    right: np.ndarray  # (N, n) each node's correction relative to the path arriving there


def smooth(nodes: NodeStore, estimated: np.ndarray, clk: tuple[int, int] | None) -> Smoothed:
    """Run the backward pass over the forward filter's nodes."""
    t = nodes.column("t")
    dx = nodes.column("dx")
    consider = ~estimated
    xs, Ps = rts_backward(nodes.column("G"), nodes.column("P_prior"), nodes.column("P_post"), dx, consider,
                          nodes.column("G0") if consider.any() else None)
    xs[:, ~estimated] = 0.0  # consider states: their smoothed values steer the others, never fed back
    clock = nodes.column("clock").reshape(-1, 2).copy()
    if clk is not None and len(t):
        clock[:, 0] -= xs[:, clk[0]]  # clock errors are estimate − truth, as the filter feeds them back
        clock[:, 1] -= xs[:, clk[1]]
    right = xs + dx + nodes.column("shift")
    return Smoothed(t, xs, Ps, np.column_stack([t, clock]) if len(t) else np.zeros((0, 3)), right)


def smooth_rows(out_t: np.ndarray, out_nav: np.ndarray, out_sens: np.ndarray, out_pdiag: np.ndarray,
                out_pblk: np.ndarray, nodes: NodeStore, sm: Smoothed, off: np.ndarray) -> None:
    """Apply :func:`correct_rows` with the node corrections of ``sm`` (arrays changed in place)."""
    if not len(sm.t):
        return
    n_blk = np.empty((len(sm.t), 3, 3, 3))
    for b in range(3):
        n_blk[:, b] = sm.Ps[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3]
    ps_diag = np.ascontiguousarray(np.diagonal(sm.Ps, axis1=1, axis2=2))
    correct_rows(out_t, out_nav, out_sens, out_pdiag, out_pblk, sm.t, sm.xs, sm.right, ps_diag, n_blk, off,
                 nodes.sens_width)
