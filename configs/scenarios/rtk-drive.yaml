# RTK/PPK drive (issue 23): one hour around a block in Turin with a base station 10 km away.
# 5 min static start, 13 laps (four right turns, stops, a climb every third lap), 100 s static end.
# Rover and base: GPS L1C/A + L2C, Galileo E1 + E5a, BeiDou B1I + B2I, GLONASS L1 + L2 (FDMA), 1 Hz;
# the same satellites, ephemerides and atmosphere; the atmosphere's spatial structure (the
# simulator's base-station defaults, simulate/atmosphere.py) leaves a few cm of DD ionosphere on L1.
# Code multipath (Gauss-Markov) and mm-level carrier multipath on both receivers; four explicit slips
# (two half-cycle slips) and one on the base, plus random slips (rover 0.1 per signal-hour, base 0.02), all listed in
# truth.h5 /truth/slips; one 30 s gap in the base data.
#
#   insgnss simulate configs/scenarios/rtk-drive.yaml -o build/rtk-drive
#   -> receiver.gps / base.gps (RANGE), receiver.obs / base.obs / receiver.nav (RINEX 3.04),
#      span.gps, imu.adis, truth.h5 (+ /truth/base_position, /truth/slips),
#      trial.h5 (+ /base/obs, /base/epochs, /base/position)
seed: 20261224
start: {lat_deg: 45.0703, lon_deg: 7.6869, h_m: 240.0, heading_deg: 20.0, gps_week: 2300, sow_s: 345600.0}
motion:
  - {kind: static, duration_s: 300}
  # lap 1
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 2
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 3
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: climb, rate_m_s: 0.5, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 4
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 5
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 6
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: climb, rate_m_s: 0.5, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 7
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 8
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 9
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: climb, rate_m_s: 0.5, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 10
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 11
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 12
  - {kind: accelerate, to_speed_m_s: 10, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: climb, rate_m_s: 0.5, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  # lap 13
  - {kind: accelerate, to_speed_m_s: 12, duration_s: 8}
  - {kind: cruise, duration_s: 55}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 12}
  - {kind: cruise, duration_s: 43}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: cruise, duration_s: 35}
  - {kind: turn, rate_deg_s: 9, duration_s: 10}
  - {kind: stop, duration_s: 8}
  - {kind: static, duration_s: 10}
  - {kind: static, duration_s: 100}
imu:
  rate_hz: 200
  preset: adis16488
gnss:
  rate_hz: 1
  lever_arm_m: [0.0, 0.4, 1.3]
  systems: [GPS, GALILEO, BEIDOU, GLONASS]
  signals: {GPS: [C1C, C2S], GALILEO: [C1C, C5Q], BEIDOU: [C2I, C7I], GLONASS: [C1C, C2C]}
  isb_m: {GALILEO: 3.0, BEIDOU: -5.0, GLONASS: 12.0}
  mask_deg: 10
  clock: {bias0_m: 120000.0, drift0_m_s: 120.0, ms_steps: true}
  errors:
    psr_sigma_m: 0.3
    adr_sigma_cycles: 0.01
    multipath_sigma_m: 0.5
    multipath_tau_s: 2.0              # code multipath decorrelates fast while driving
    phase_multipath_alpha: 0.05       # carrier multipath: ~1.5 mm at zenith, ~9 mm at 10 deg (L1)
    reflector_height_m: 1.5
  slips:
    - {t_s: 900, system: GPS, prn: 4, signal: C1C, cycles: 3}
    - {t_s: 1500, system: GALILEO, prn: 2, signal: C5Q, cycles: -1.5}     # half-cycle slip
    - {t_s: 2100, system: GLONASS, prn: 18, signal: C2C, cycles: 7}
    - {t_s: 2700, system: BEIDOU, prn: 20, signal: C2I, cycles: 0.5}       # half-cycle slip
  random_slips: {rate_per_h: 0.1, max_cycles: 20, half_cycle_fraction: 0.25}
base:
  offset_enu_km: [8.0, 6.0, 0.0]    # 10 km north-east of the start
  rate_hz: 1
  mask_deg: 10
  clock: {bias0_m: -45000.0, drift0_m_s: -12.0}
  errors: {psr_sigma_m: 0.3, adr_sigma_cycles: 0.005, multipath_sigma_m: 0.3, multipath_tau_s: 120.0,
           phase_multipath_alpha: 0.05, reflector_height_m: 2.0}
  gaps: [[1800, 1830]]
  slips:
    - {t_s: 2400, system: GPS, prn: 4, signal: C2S, cycles: -2}
  random_slips: {rate_per_h: 0.02, max_cycles: 10}
reference: {rate_hz: 10}
outputs: {adis: true, rawimusx: false, trial: true, rinex: true}
