"""Filter initialization: alignment (thesis §2.2.6) → initial navigation state, sensor estimates, P0.

Modes (``alignment.mode``):

* ``static`` — level on the first ``static_span_s`` of IMU data (eqs 2.47–2.48; refuses when the
  IMU moves), estimate the gyro bias from the same span (mean rate minus the Earth rate: with
  ``heading_deg`` given all of it, else its vertical part, the unknown heading leaving the
  horizontal Earth rate ω_ie·cos(lat) in the horizontal axes, see :func:`static_gyro_bias_cov`),
  then take the heading from the first GNSS velocity with speed ≥ ``min_speed_m_s`` (eq. 2.53)
  unless ``heading_deg`` is given;
* ``kinematic`` — no static span: roll = pitch = 0 (σ ≥ 5°), heading from GNSS velocity;
* ``given`` — roll/pitch/heading from the config, starting at the first GNSS epoch;
* ``reference`` — position, velocity and attitude from the reference at the alignment epoch:
  the first GNSS epoch with a reference attitude within 0.5 s; position and velocity are the
  reference's interpolated at the start IMU sample, moved from the reference point to the IMU
  by ``output.reference_lever_arm_m`` (simulation studies; ``heading_error_deg`` perturbs it).

Navigation starts at the IMU sample at or after the chosen GNSS epoch, from the GNSS position
minus the lever arm, moved along the GNSS velocity to that sample time (mode ``reference``: the
reference's position and velocity at that sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli.config import AlignmentCfg, ImuErrorsSI
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.measurements.lc import LcMeasurement
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.nav.alignment import kinematic_heading, level
from insgnss_cli.nav.earth import OMEGA_IE, C_e_l, ecef_to_geodetic
from insgnss_cli.nav.frames import euler_to_C_b_l, euler_to_q_b_e, quat_to_dcm

DEG = math.pi / 180.0

PRECISE_HEADING_SIGMA_DEG = 3.0  # a slow mover's GNSS heading this good is good enough to start

@dataclass
class Initial:
    k_start: int  # IMU sample index of the initial state
    nav: np.ndarray  # r_e, v_e, q_b_e
    sens: np.ndarray  # (layout.sens_width(),) sensor estimates and estimated parameters (states.py)
    P: np.ndarray
    info: dict = field(default_factory=dict)  # what was used, for the report


def _meas_enu_velocity(meas: list[LcMeasurement]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.array([m.t for m in meas if m.v_e is not None])
    v_enu, sig = [], []
    for m in meas:
        if m.v_e is None:
            continue
        lat, lon, _ = ecef_to_geodetic(m.r_e[None, :])
        C = C_e_l(lat[0], lon[0])
        v_enu.append(C @ m.v_e)
        sig.append(np.sqrt(np.diag(C @ m.R_vel @ C.T))[:2])
    return t, np.array(v_enu).reshape(-1, 3), np.array(sig).reshape(-1, 2)


def initialize(t_imu: np.ndarray, dtheta_b: np.ndarray, dvel_b: np.ndarray, meas: list[LcMeasurement],
               reference: dict | None, cfg: AlignmentCfg, errors: ImuErrorsSI, layout: StateLayout,
               lever_b: np.ndarray, reference_lever_b: np.ndarray | None = None, t0: float | None = None) -> Initial:
    """Alignment and P0 for the filter (see module docstring). ``reference_lever_b``: where the
    reference point lies from the IMU in the body frame (mode ``reference``); ``t0``: the time
    messages count from (the trial's first IMU sample, the config's time base; default t_imu[0]).

    Defaults that do not fit the data give way with a warning (``info["warnings"]``) instead of a
    refusal, when the user did not set them: the default static mode becomes kinematic when the
    IMU moves in the static span, the default ``min_speed_m_s`` a heading-σ criterion when the
    GNSS speed never reaches it (a pedestrian). Set keys are kept, and a refusal names them."""
    t_ref = float(t_imu[0] if t0 is None else t0)
    info: dict = {"mode": cfg.mode}
    warnings: list[str] = []
    roll = pitch = None
    bg_static = static_f_b = None
    t_min = t_imu[0]
    if cfg.mode == "static":
        try:
            lev = level(t_imu, dtheta_b, dvel_b, span_s=cfg.static_span_s)
        except InputError as exc:
            a, b = t_imu[0] - t_ref, t_imu[0] - t_ref + cfg.static_span_s
            if "mode" in cfg.model_fields_set:
                raise InputError(f"static alignment over {a:.1f}–{b:.1f} s (seconds after the trial's first IMU "
                                 f"sample): {exc.message}; set alignment.static_span_s to a still span at the "
                                 "start, or alignment.mode: kinematic for a moving start",
                                 "alignment.mode") from None
            warnings.append(f"alignment: the default static leveling over {a:.1f}–{b:.1f} s was refused "
                            f"({exc.message}); aligned kinematically instead (roll = pitch = 0, σ 5°): set "
                            "alignment.mode (kinematic, or static with alignment.static_span_s) to choose")
            cfg = cfg.model_copy(update={"mode": "kinematic"})
            info["mode"] = "kinematic"
    if cfg.mode == "static":
        roll, pitch = lev.roll, lev.pitch
        t_min = lev.t_end
        heading_at_rest = None if cfg.heading_deg is None else (cfg.heading_deg + cfg.heading_error_deg) * DEG
        bg_static = _static_gyro_bias(t_imu, dtheta_b, lev, meas, heading_at_rest)
        static_f_b = lev.f_b
        info.update({"static_span_s": cfg.static_span_s, "roll_deg": math.degrees(roll),
                     "pitch_deg": math.degrees(pitch), "gyro_bias_deg_h": list(np.degrees(bg_static) * 3600)})
    usable = [m for m in meas if m.t >= t_min and m.t > t_imu[0]]
    if not usable:
        raise InputError(f"no GNSS epoch after t = {t_min - t_imu[0]:.1f} s to start the filter", "alignment")
    heading = None if cfg.heading_deg is None else cfg.heading_deg * DEG
    heading_sigma = None
    start = usable[0]
    if cfg.mode == "reference":
        start, roll, pitch, heading = _from_reference(reference, usable)
    elif cfg.mode == "given":
        if None in (cfg.roll_deg, cfg.pitch_deg, cfg.heading_deg):
            raise InputError("mode 'given' needs roll_deg, pitch_deg and heading_deg", "alignment")
        roll, pitch = cfg.roll_deg * DEG, cfg.pitch_deg * DEG
    elif heading is None:
        t_v, v_enu, sig = _meas_enu_velocity(usable)
        try:
            kh = kinematic_heading(t_v, v_enu, sig, cfg.min_speed_m_s)
        except InputError as exc:
            if "min_speed_m_s" in cfg.model_fields_set:
                raise InputError(f"{exc.message.partition(';')[0]}: lower alignment.min_speed_m_s, or give "
                                 "alignment.heading_deg", "alignment.min_speed_m_s") from None
            kh = kinematic_heading(t_v, v_enu, sig, max_sigma_rad=PRECISE_HEADING_SIGMA_DEG * DEG)
            warnings.append(f"alignment: {exc.message.partition(';')[0]} (alignment.min_speed_m_s default): heading "
                            f"from the first GNSS velocity with a heading σ ≤ {PRECISE_HEADING_SIGMA_DEG:g}° "
                            f"instead, at {kh.t - t_ref:.1f} s ({kh.speed:.2f} m/s, σ {math.degrees(kh.sigma):.1f}°)")
        heading, heading_sigma = kh.heading, kh.sigma
        start = next(m for m in usable if m.t == kh.t)
        info.update({"heading_from": "GNSS velocity", "heading_speed_m_s": kh.speed})
    if roll is None:
        roll = pitch = 0.0
    heading = heading + cfg.heading_error_deg * DEG
    info.update({"start_t": start.t, "heading_deg": math.degrees(heading) % 360.0})
    if warnings:
        info["warnings"] = warnings
    init = _state_at(t_imu, start, roll, pitch, heading, heading_sigma, bg_static, static_f_b, cfg, errors, layout,
                     lever_b, info)
    if cfg.mode == "reference":  # position and velocity from the reference too, at the start sample
        _reference_position_velocity(init, t_imu, reference, reference_lever_b)
    return init


def _reference_position_velocity(init: Initial, t_imu: np.ndarray, reference: dict,
                                 reference_lever_b: np.ndarray | None) -> None:
    """Put the reference's position and velocity, interpolated at the start IMU sample, into the
    initial state (mode ``reference``); the reference point lies ``reference_lever_b`` (body
    frame, ``output.reference_lever_arm_m``) from the IMU: r_imu = r_ref − C_b_e · lever."""
    from insgnss_cli.nav.earth import geodetic_to_ecef

    t_k = float(t_imu[init.k_start])
    t_ref = np.asarray(reference["t"], dtype=float)
    lat, lon, h = (float(np.interp(t_k, t_ref, np.asarray(reference[c], dtype=float))) for c in ("lat", "lon", "h"))
    v_enu = np.array([np.interp(t_k, t_ref, np.asarray(reference["v_enu"], dtype=float)[:, i]) for i in range(3)])
    r = geodetic_to_ecef(lat, lon, h)
    if reference_lever_b is not None:
        r = r - quat_to_dcm(init.nav[6:10]) @ np.asarray(reference_lever_b, dtype=float)
    init.nav[0:3] = r
    init.nav[3:6] = C_e_l(lat, lon).T @ v_enu if np.all(np.isfinite(v_enu)) else init.nav[3:6]
    init.info.update({"position_velocity_from": "reference"})


def _static_gyro_bias(t: np.ndarray, dtheta_b: np.ndarray, lev, meas: list[LcMeasurement],
                      heading: float | None) -> np.ndarray:
    """Mean gyro rate over the leveling span minus the Earth rate ω_ie^b = C_b_lᵀ ω_ie^l, with
    ω_ie^l = ω_ie (0, cos φ, sin φ) (ENU) when the ``heading`` at rest is known, else its vertical
    part ω_ie (0, 0, sin φ) alone, which C_b_lᵀ maps without the heading."""
    sel = (t > lev.t_start) & (t <= lev.t_end)
    w = dtheta_b[sel].sum(axis=0) / (lev.t_end - lev.t_start)
    lat = ecef_to_geodetic(meas[0].r_e[None, :])[0][0] if meas else 0.0
    north = 0.0 if heading is None else OMEGA_IE * math.cos(lat)
    C_b_l = euler_to_C_b_l(lev.roll, lev.pitch, 0.0 if heading is None else heading)
    return w - C_b_l.T @ np.array([0.0, north, OMEGA_IE * math.sin(lat)])


def static_gyro_bias_cov(f_b: np.ndarray, lat: float, span_s: float, arw: float, bg_sigma: float,
                         bg_tau_s: float, heading_sigma: float | None = None,
                         east_b: np.ndarray | None = None) -> np.ndarray:
    """1σ covariance (3×3, body) of the error of :func:`_static_gyro_bias`, the mean rate over a
    static span of ``span_s`` minus the Earth rate:

    * white noise: ARW²/T per axis (the mean of T seconds of rate noise);
    * in-run bias drift: the Gauss–Markov bias (σ, τ) moves during the span, its span mean differs
      from its value at the end by var ≈ (2σ²/τ)·T/3 (random-walk approximation, T ≪ τ);
    * the horizontal Earth rate ω_ie·cos(lat): when the heading at rest is unknown it is left in,
      in the level plane (⊥ the mean specific force) at an unknown azimuth — variance
      (ω_ie·cos lat)²/2 per level axis, none along the vertical; when the heading is given with
      σ ``heading_sigma`` it is taken out, and a heading error δψ leaves ω_ie·cos(lat)·δψ along
      the level east axis (``east_b``, body) — variance (ω_ie·cos lat·σ_ψ)² along it.

    The estimate is of the whole bias (turn-on + in-run) at the end of the span, so with 27/29
    states the turn-on state carries −(in-run) (:func:`_state_at`).
    """
    u = np.asarray(f_b, dtype=float) / np.linalg.norm(f_b)
    white = arw**2 / span_s + 2.0 * bg_sigma**2 * span_s / (3.0 * bg_tau_s)
    if heading_sigma is not None:
        e = np.asarray(east_b, dtype=float)
        return white * np.eye(3) + (OMEGA_IE * math.cos(lat) * heading_sigma) ** 2 * np.outer(e, e)
    horizontal = 0.5 * (OMEGA_IE * math.cos(lat)) ** 2
    return white * np.eye(3) + horizontal * (np.eye(3) - np.outer(u, u))


def _from_reference(reference: dict | None, usable: list[LcMeasurement]):
    if reference is None or not len(reference["t"]):
        raise InputError("alignment mode 'reference' needs a reference trajectory", "alignment")
    t_ref = reference["t"]
    for m in usable:
        k = int(np.searchsorted(t_ref, m.t))
        if k < len(t_ref) and abs(t_ref[k] - m.t) < 0.5 and np.isfinite(reference["heading"][k]):
            return m, float(reference["roll"][k]), float(reference["pitch"][k]), float(reference["heading"][k])
    raise InputError("no reference attitude at a GNSS epoch", "alignment")


def _state_at(t_imu, meas: LcMeasurement, roll, pitch, heading, heading_sigma, bg_static, static_f_b,
              cfg: AlignmentCfg, errors: ImuErrorsSI, layout: StateLayout, lever_b, info) -> Initial:
    k = int(np.searchsorted(t_imu, meas.t))
    if k >= len(t_imu) - 1:
        raise InputError("the IMU data end before the first usable GNSS epoch", "alignment")
    lat, lon, _ = (x[0] for x in ecef_to_geodetic(meas.r_e[None, :]))
    q = euler_to_q_b_e(roll, pitch, heading, lat, lon)
    v = meas.v_e if meas.v_e is not None else np.zeros(3)
    r = meas.r_e - quat_to_dcm(q) @ lever_b + v * (t_imu[k] - meas.t)
    nav = np.concatenate((r, v, q))
    sens = np.zeros(layout.sens_width())
    P = np.zeros((layout.n, layout.n))
    pos_var = np.diag(meas.R_pos) if cfg.pos_sigma_m is None else np.full(3, cfg.pos_sigma_m**2)
    P[layout["pos"], layout["pos"]] = np.diag(pos_var)
    P[layout["vel"], layout["vel"]] = np.eye(3) * cfg.vel_sigma_m_s**2
    rp = cfg.roll_pitch_sigma_deg * DEG if cfg.mode != "kinematic" else max(cfg.roll_pitch_sigma_deg, 5.0) * DEG
    hs = cfg.heading_sigma_deg * DEG if cfg.heading_sigma_deg else (heading_sigma or 5.0 * DEG)
    hs = math.hypot(hs, cfg.heading_error_deg * DEG)
    C_l_e = C_e_l(lat, lon).T  # attitude σ's are ENU-tilt/heading; ψ is in ECEF
    P[layout["att"], layout["att"]] = C_l_e @ np.diag([rp**2, rp**2, hs**2]) @ C_l_e.T
    n = errors.noise
    turn_on_g, turn_on_a = errors.bg_turn_on_sigma, errors.ba_turn_on_sigma
    if bg_static is not None:  # into bg_ton (27/29 states) or the single gyro bias (15/17)
        i = 9 if "bg_ton" in layout else 3
        sens[i : i + 3] = bg_static
    if "bg_ton" in layout:
        P[layout["ba"], layout["ba"]] = np.eye(3) * n.ba_sigma**2
        P[layout["bg"], layout["bg"]] = np.eye(3) * n.bg_sigma**2
        P[layout["ba_ton"], layout["ba_ton"]] = np.eye(3) * turn_on_a**2
        P[layout["bg_ton"], layout["bg_ton"]] = np.eye(3) * turn_on_g**2
        P[layout["sa"], layout["sa"]] = np.eye(3) * n.sa_sigma**2
        P[layout["sg"], layout["sg"]] = np.eye(3) * n.sg_sigma**2
    else:  # 15 states: one bias per triad holds the turn-on and the in-run parts
        P[layout["ba"], layout["ba"]] = np.eye(3) * (n.ba_sigma**2 + turn_on_a**2)
        P[layout["bg"], layout["bg"]] = np.eye(3) * (n.bg_sigma**2 + turn_on_g**2)
        if "sa" in layout:  # scale factors as consider states (states.py)
            P[layout["sa"], layout["sa"]] = np.eye(3) * n.sa_sigma**2
            P[layout["sg"], layout["sg"]] = np.eye(3) * n.sg_sigma**2
    if "ma" in layout:  # axis misalignments as consider states (states.py)
        P[layout["ma"], layout["ma"]] = np.eye(6) * errors.ma_sigma**2
        P[layout["mg"], layout["mg"]] = np.eye(6) * errors.mg_sigma**2
    if bg_static is not None:  # the static span measured the whole gyro bias at that time
        given = cfg.heading_deg is not None  # the heading at rest: _static_gyro_bias took all of ω_ie out
        east_b = euler_to_C_b_l(roll, pitch, heading)[0] if given else None  # row 0 of C_b_l: east in body
        S = static_gyro_bias_cov(static_f_b, lat, cfg.static_span_s, n.arw, n.bg_sigma, n.bg_tau_s,
                                 hs if given else None, east_b)
        if "bg_ton" in layout:  # bg_ton holds the estimate of ton + GM: δbg_ton = −δbg_gm − ε
            gm = P[layout["bg"], layout["bg"]]
            P[layout["bg_ton"], layout["bg_ton"]] = S + gm
            P[layout["bg"], layout["bg_ton"]] = P[layout["bg_ton"], layout["bg"]] = -gm
        else:
            P[layout["bg"], layout["bg"]] = S
    if "clk" in layout:
        P[layout["clk"], layout["clk"]] = 1.0e6
        P[layout["clk_drift"], layout["clk_drift"]] = 1.0e4
    if "isb" in layout:  # inter-system biases (TC, several GNSS): as loose as the clock bias
        P[layout["isb"], layout["isb"]] = np.eye(layout["isb"].stop - layout["isb"].start) * 1.0e6
    info.update({"start_imu_index": k, "initial_sigma": {
        "position_m": np.sqrt(pos_var).tolist(), "velocity_m_s": cfg.vel_sigma_m_s,
        "roll_pitch_deg": math.degrees(rp), "heading_deg": math.degrees(hs)}})  # fmt: skip
    return Initial(k, nav, sens, P, info)


def parameter_prior(init: Initial, layout: StateLayout, lever_arm_m: float, time_offset_s: float,
                    mounting_rad: float) -> None:
    """P0 of the estimated parameters (``filter.estimate``, states.py), uncorrelated, σ per axis
    from ``filter.estimate_sigma``; their estimates start at zero (the configured values)."""
    for block, sigma in (("lever", lever_arm_m), ("dt_imu", time_offset_s), ("mount", mounting_rad)):
        if block in layout:
            s = layout[block]
            init.P[s, s] = np.eye(s.stop - s.start) * sigma**2
    if layout.estimates():
        init.info["estimated_prior_sigma"] = {"lever_arm_m": lever_arm_m, "time_offset_s": time_offset_s,
                                              "mounting_deg": math.degrees(mounting_rad)}
