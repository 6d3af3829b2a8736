"""Named error-state blocks (thesis §4.3.1). Nothing else indexes the state by bare numbers.

Block order (thesis eqs 4.11, 4.15 and §4.3.1.3):

==========  ====  =================================================================
block       size  meaning (all errors are estimate − truth, closed loop)
==========  ====  =================================================================
pos         3     δr^e, ECEF position error [m]
vel         3     δv^e, ECEF velocity error [m/s]
att         3     ψ^e, attitude error: Ĉ_b^e = (I + [ψ×]) C_b^e (φ-angle, eq. 4.6) [rad]
ba          3     accelerometer in-run bias left in the compensated output (Gauss–Markov) [m/s²]
bg          3     gyro in-run bias left in the compensated output (Gauss–Markov) [rad/s]
ba_ton      3     accelerometer turn-on bias (random constant, eq. 4.14) [m/s²]      27/29 only
bg_ton      3     gyro turn-on bias [rad/s]                                            27/29 only
sa          3     accelerometer scale-factor error (Gauss–Markov, eq. 4.13) [1]       27/29 only
sg          3     gyro scale-factor error [1]                  27/29; 15/17 as consider states (below)
ma          6     accelerometer axis misalignment, off-diagonal (xy, xz, yx, yz, zx, zy) [rad]  consider
mg          6     gyro axis misalignment, same order [rad]               (``consider_misalignment``)
lever       3     δl = l̂ − l, antenna lever-arm correction, body frame [m]   ``filter.estimate``
dt_imu      1     δτ = τ̂ − τ, IMU time-offset correction [s]                 ``filter.estimate``
mount       3     δμ = μ̂ − μ, body→vehicle-frame rotation (constraints) [rad] ``filter.estimate``
clk         1     receiver clock bias c·dt [m]                                          TC only
clk_drift   1     receiver clock drift c·ḋt [m/s]                                       TC only
isb         K     inter-system biases [m], one per extra system present (TC only, last)
==========  ====  =================================================================

Receiver clock with several GNSS (TC): ``clk`` is the clock of the *reference system* — GPS when
GPS is used, else the first system used in code order (schema.SYSTEMS), the rule of gnss/spp.py —
and each further system k has its pseudoranges modelled with ``clk + isb[k]``; one clock drift
for all systems (the Doppler of every system sees the same oscillator). The ISBs are random walks
(PSD ``gnss.isb_psd_m2_s``, process.py). So the thesis' 17/29 states stay 17/29 for a run on
one system, and every extra system adds one state: n = 17/29 (+ 6 consider) + K.

Sensor-error states are the residual errors of the compensated measurements: with the
estimates b̂, ŝ fed back, f̂ = f + ba + ba_ton + diag(f̂)·sa + noise.

Consider states (Schmidt–Kalman filter, S. F. Schmidt 1966): the 15/17-state variants do not
estimate the scale factors, yet the IMU has them (σ from the preset; the sample's ADIS16488: 1 %
gyro, 0.5 % accel). Leaving them out of P makes the filter overconfident after every turn (the
heading error grows by s_z·Δψ: 0.77° per 90° turn at s_z = 0.86 %). With
``consider_scale_factors`` the sa and sg blocks are appended as *consider* states: P propagates
them (same model as the 27/29-state filter, except that diag(g_b)·sa — a constant bias while the
attitude holds — is left to ba, see ``process.error_dynamics``), so P carries their effect and
its correlations; their gain rows are zero, so they are never estimated or fed back (their
estimates stay 0) and the solution is that of a 15/17-state filter whose gain knows about them.

Axis misalignment (``consider_misalignment``, any variant): the measured triads are
f̃ = (I + M_a) f, ω̃ = (I + M_g) ω with small off-diagonal M (non-orthogonality and mounting of
each axis; the ADIS16488 data sheet: 0.05° gyro, 0.035° accel). No variant estimates them: with
the switch the 6 + 6 couplings enter P as consider states (random constants), which closes the
attitude consistency gap they otherwise leave (roll/pitch errors of 0.05–0.09° against σ ≈ 0.02°
after turns). The cost is 12 more states in P.

Estimated parameters (``filter.estimate: [lever_arm, time_offset, mounting]``, any variant): the
blocks ``lever``, ``dt_imu``, ``mount`` (random constants, ṗ = 0) sit after the sensor and
misalignment blocks and before the clock. Their values live in the nominal state, in the slots
:data:`PAR_LEVER`, :data:`PAR_DT`, :data:`PAR_MOUNT` of the sensor/parameter vector ``sens``
(which then has :data:`SENS_PARAMS` entries; the misalignment slots stay zero without
``consider_misalignment``), so that feedback, the UKF's candidates and the smoother carry them
like the sensor estimates; the compiled IMU compensation ignores them. Errors are estimate −
truth and the feedback subtracts (p̂ ← p̂ − δp).

* lever arm: the measurement models use l = ``gnss.lever_arm_m`` + l̂ (``estimation/measurements/antenna.py``);
* time offset τ, the same sign as ``imu.time_offset_s`` (``pipeline/inputs.py``: IMU time =
  tag + offset): the calibrated offset is ``imu.time_offset_s`` + τ̂. With the IMU tags τ short,
  the INS state the loop holds at time t is the true state at t + τ, so a GNSS measurement at t
  sees the INS at t − τ: to first order r_a(t) = r̂_a − v̂_a τ, v_a(t) = v̂_a − â_a τ;
* mounting μ: the constraints (NHC) hold in the vehicle frame v, v_v = (I − [μ×]) v_b (the vehicle
  axes are the body axes turned by +μ; μ is a rotation vector in body axes x right, y forward,
  z up: μ_z > 0 turns the vehicle's forward axis to the left of the body's). Observable only with
  the NHC: its lateral row sees μ_z, its vertical row μ_x; μ_y (about the forward axis) is never
  observable from velocity constraints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from insgnss_cli.errors import InputError

_BASE = (("pos", 3), ("vel", 3), ("att", 3), ("ba", 3), ("bg", 3))
_EXTENDED = (("ba_ton", 3), ("bg_ton", 3), ("sa", 3), ("sg", 3))
_MISALIGNMENT = (("ma", 6), ("mg", 6))
_CLOCK = (("clk", 1), ("clk_drift", 1))
_PARAMS = (("lever", 3), ("dt_imu", 1), ("mount", 3))
_ESTIMATE_BLOCK = {"lever_arm": "lever", "time_offset": "dt_imu", "mounting": "mount"}  # config name → block
ESTIMATE_NAMES = tuple(_ESTIMATE_BLOCK)
_ISB = "isb"
ALLOWED = {"lc": (15, 27), "tc": (17, 29)}


@dataclass(frozen=True)
class StateLayout:
    """Sizes and offsets of the error-state blocks of one filter variant."""

    n: int
    blocks: dict[str, slice] = field(default_factory=dict)
    consider: frozenset[str] = frozenset()  # blocks kept in P but never estimated (zero gain)
    isb_systems: tuple[int, ...] = ()  # system codes of the isb states, in state order (TC)

    def __getitem__(self, name: str) -> slice:
        return self.blocks[name]

    def __contains__(self, name: str) -> bool:
        return name in self.blocks

    def offset(self, name: str) -> int:
        """Start index of a block, or −1 when the variant does not have it (for compiled code)."""
        return self.blocks[name].start if name in self.blocks else -1

    def offsets(self) -> np.ndarray:
        """Offsets of every known block in the order of :data:`BLOCK_NAMES` (−1 = absent); one array
        per layout (every feedback takes it: do not modify)."""
        return self._offsets

    @cached_property
    def _offsets(self) -> np.ndarray:
        return np.array([self.offset(b) for b in BLOCK_NAMES], dtype=np.int64)

    def estimated(self, name: str) -> bool:
        """Whether a block is present and estimated (not a consider block)."""
        return name in self.blocks and name not in self.consider

    def consider_mask(self) -> np.ndarray | None:
        """Boolean mask (n,) of the consider states, or None when there are none."""
        if not self.consider:
            return None
        m = np.zeros(self.n, dtype=bool)
        for name in self.consider:
            m[self.blocks[name]] = True
        return m

    def clock_indices(self) -> np.ndarray:
        """State indices of the receiver clock vector [c·dt, c·ḋt, ISB_1..ISB_K] (TC; the order of
        the loop's ``clock`` array)."""
        idx = [self.offset("clk"), self.offset("clk_drift")]
        if _ISB in self.blocks:
            idx += list(range(self.blocks[_ISB].start, self.blocks[_ISB].stop))
        return np.array(idx, dtype=np.int64)

    def sens_width(self) -> int:
        """Width of the sensor-estimate vector (kernels): misalignment blocks need the long form."""
        if any(b in self.blocks for b, _ in _PARAMS):
            return SENS_PARAMS
        return SENS_MISALIGNED if "ma" in self.blocks else SENS_BASE

    def estimates(self) -> tuple[str, ...]:
        """The estimated-parameter blocks present (``lever``, ``dt_imu``, ``mount``)."""
        return tuple(b for b, _ in _PARAMS if b in self.blocks)

    def block_of(self, index: int) -> str:
        """Name of the block that holds state ``index`` (for error messages)."""
        for name, s in self.blocks.items():
            if s.start <= index < s.stop:
                return name
        raise IndexError(index)


BLOCK_NAMES = (tuple(n for n, _ in (*_BASE, *_EXTENDED, *_CLOCK)) + (_ISB,) + tuple(n for n, _ in _MISALIGNMENT)
               + tuple(n for n, _ in _PARAMS))
# indices into StateLayout.offsets(), for the compiled kernels (the isb block is always the last
# block of the state: compiled code takes it to run from off[I_ISB] to n)
(I_POS, I_VEL, I_ATT, I_BA, I_BG, I_BA_TON, I_BG_TON, I_SA, I_SG, I_CLK, I_CLK_DRIFT,
 I_ISB, I_MA, I_MG, I_LEVER, I_DT, I_MOUNT) = range(len(BLOCK_NAMES))
# the (row, column) of M for each of the 6 states of a misalignment block
MISALIGNMENT_PAIRS = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
MIS_ROW = np.array([p[0] for p in MISALIGNMENT_PAIRS], dtype=np.int64)  # (for compiled code)
MIS_COL = np.array([p[1] for p in MISALIGNMENT_PAIRS], dtype=np.int64)
SENS_BASE, SENS_MISALIGNED = 18, 30  # width of the sensor-estimate vector without / with ma, mg (kernels)
# The sensor/parameter vector ``sens`` (the one place its layout is written down; kernels.py):
#   0:3 ba, 3:6 bg, 6:9 ba_ton, 9:12 bg_ton, 12:15 sa, 15:18 sg   (SENS_BASE)
#   18:24 M_a, 24:30 M_g off-diagonals (MISALIGNMENT_PAIRS order)  (SENS_MISALIGNED)
#   30:33 lever-arm correction l̂ [m, body], 33 IMU time-offset correction τ̂ [s],
#   34:37 mounting μ̂ [rad, body]                                     (SENS_PARAMS, filter.estimate)
PAR_LEVER, PAR_DT, PAR_MOUNT = 30, 33, 34
SENS_PARAMS = 37
PAR_SLICE = {"lever": slice(PAR_LEVER, PAR_LEVER + 3), "dt_imu": slice(PAR_DT, PAR_DT + 1),
             "mount": slice(PAR_MOUNT, PAR_MOUNT + 3)}  # block → its slot in ``sens``


def layout(states: int, coupling: str, consider_scale_factors: bool = False,
           isb_systems: tuple[int, ...] = (), consider_misalignment: bool = False,
           estimate: tuple[str, ...] = ()) -> StateLayout:
    """The error-state layout of a filter variant: 15/27 states (LC) or 17/29 (TC); with
    ``consider_scale_factors`` the 15/17-state variants carry sa, sg as consider states; with
    ``isb_systems`` (TC only) one inter-system-bias state per system code given, appended last;
    ``estimate``: the estimated parameters (``filter.estimate`` names: lever_arm, time_offset,
    mounting), blocks before the clock in the order of the table above."""
    if coupling not in ALLOWED or states not in ALLOWED[coupling]:
        allowed = ", ".join(f"{c}: {'/'.join(map(str, s))}" for c, s in ALLOWED.items())
        raise InputError(f"{states} states is not a {coupling!r} variant (allowed {allowed})", "filter.states")
    isb_systems = tuple(int(x) for x in isb_systems)
    unknown = [e for e in estimate if e not in _ESTIMATE_BLOCK]
    if unknown:
        raise InputError(f"unknown estimated parameter {unknown[0]!r} (allowed: {', '.join(ESTIMATE_NAMES)})",
                         "filter.estimate")
    wanted = {_ESTIMATE_BLOCK[e] for e in estimate}
    if isb_systems and coupling != "tc":
        raise InputError("inter-system bias states are part of the tightly coupled model only", "filter.coupling")
    full = states in (27, 29)
    consider = not full and consider_scale_factors
    parts = [*_BASE, *(_EXTENDED if full else ()), *(_EXTENDED[2:] if consider else ()),
             *(_MISALIGNMENT if consider_misalignment else ()),
             *((b, k) for b, k in _PARAMS if b in wanted),
             *(_CLOCK if coupling == "tc" else ()), *(((_ISB, len(isb_systems)),) if isb_systems else ())]
    blocks, i = {}, 0
    for name, size in parts:
        blocks[name] = slice(i, i + size)
        i += size
    considered = ({"sa", "sg"} if consider else set()) | ({"ma", "mg"} if consider_misalignment else set())
    return StateLayout(i, blocks, frozenset(considered), isb_systems)
