# Urban RTK drive (issue 23): 22 minutes of slow city laps in Wuhan with a base station 10 km away.
# 60 s static start, 5 laps at 8 m/s; five canyons leaving 2-4 satellites (all systems together) for
# 20 s each, two wider canyons with a 35 deg mask, three full 10 s GNSS outages, and cycle slips on
# a street with many reflections: explicit ones plus random slips at 1 per signal-hour on the rover.
# Rover and base: GPS L1C/A + L2C, Galileo E1 + E5a, BeiDou B1I + B2I, GLONASS L1 + L2, 1 Hz;
# strong code multipath and carrier multipath on the rover. IMU: ADIS16488 preset at 200 Hz.
#
#   insgnss simulate configs/scenarios/urban-rtk-drive.yaml -o build/urban-rtk
seed: 20261225
start: {lat_deg: 30.5928, lon_deg: 114.3055, h_m: 35.0, heading_deg: 80.0, gps_week: 2300, sow_s: 405000.0}
motion:
  - {kind: static, duration_s: 60}
  # lap 1
  - {kind: accelerate, to_speed_m_s: 8, duration_s: 8}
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
  - {kind: accelerate, to_speed_m_s: 8, duration_s: 8}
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
  - {kind: accelerate, to_speed_m_s: 8, duration_s: 8}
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
  - {kind: accelerate, to_speed_m_s: 8, duration_s: 8}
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
  - {kind: accelerate, to_speed_m_s: 8, duration_s: 8}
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
  - {kind: static, duration_s: 20}
imu:
  rate_hz: 200
  preset: adis16488
gnss:
  rate_hz: 1
  lever_arm_m: [0.0, 0.4, 1.3]
  systems: [GPS, GALILEO, BEIDOU, GLONASS]
  signals: {GPS: [C1C, C2S], GALILEO: [C1C, C5Q], BEIDOU: [C2I, C7I], GLONASS: [C1C, C2C]}
  isb_m: {GALILEO: 3.0, BEIDOU: -5.0, GLONASS: 12.0}
  mask_deg: 15
  clock: {bias0_m: 120000.0, drift0_m_s: 120.0, ms_steps: true}
  errors:
    psr_sigma_m: 0.5
    adr_sigma_cycles: 0.015
    multipath_sigma_m: 1.5
    multipath_tau_s: 1.0
    phase_multipath_alpha: 0.1        # ~3 mm at zenith, up to ~1.5 cm (L1) low
    reflector_height_m: 1.5
  canyons:
    - {start_s: 200, end_s: 220, max_sats: 2}
    - {start_s: 330, end_s: 350, max_sats: 4}
    - {start_s: 520, end_s: 540, max_sats: 3}
    - {start_s: 760, end_s: 780, max_sats: 2}
    - {start_s: 1010, end_s: 1030, max_sats: 4}
    - {start_s: 600, end_s: 660, mask_deg: 35}
    - {start_s: 1100, end_s: 1160, mask_deg: 35}
  outages: [[420, 430], [880, 890], [1200, 1210]]
  slips:
    - {t_s: 150, system: GPS, prn: 4, signal: C1C, cycles: -4}
    - {t_s: 470, system: GALILEO, prn: 19, signal: C1C, cycles: 2.5}       # half-cycle slip
    - {t_s: 700, system: BEIDOU, prn: 38, signal: C7I, cycles: 9}
    - {t_s: 950, system: GLONASS, prn: 9, signal: C1C, cycles: -0.5}      # half-cycle slip
  random_slips: {rate_per_h: 1.0, max_cycles: 30, half_cycle_fraction: 0.3}
base:
  offset_enu_km: [-6.0, 8.0, 0.0]   # 10 km north-west of the start
  errors: {psr_sigma_m: 0.3, adr_sigma_cycles: 0.005, multipath_sigma_m: 0.3, multipath_tau_s: 120.0,
           phase_multipath_alpha: 0.05, reflector_height_m: 2.0}
  random_slips: {rate_per_h: 0.02, max_cycles: 10}
  slips:
    - {t_s: 600, system: GPS, prn: 4, signal: C1C, cycles: 5}
reference: {rate_hz: 10}
outputs: {adis: true, rawimusx: false, trial: true, rinex: true}
