# Carrier phase inside the INS filter (issue 24) on the simulated urban RTK drive: EKF, tightly coupled,
# 17 states (+ 3 ISBs), double-differenced phase and code against the trial's base (gnss.carrier: rtk),
# scored against the trial's truth (the simulator's INSPVAX reference); smoothed.
#   insgnss simulate configs/scenarios/urban-rtk-drive.yaml -o build/urban-rtk     # -> build/urban-rtk/trial.h5
#   insgnss process configs/urban-rtk.yaml
#   insgnss process configs/urban-rtk.yaml --set filter.kind=ukf --set output.dir=out/urban-rtk-ukf
#   insgnss rtk build/urban-rtk/trial.h5 -o build/urban-rtk/rtk.h5                  # GNSS only, same trial
#   python benchmarks/score_urban_rtk.py out/urban-rtk out/urban-rtk-ukf --rtk build/urban-rtk/rtk.h5   # the figures
# Another trial: --set trial=PATH (its base in /base/...). Paths resolve against this file's folder.
trial: ../build/urban-rtk/trial.h5
reference: trial
filter: {kind: ekf, coupling: tc, states: 17}
imu: {preset: adis16488}
gnss:
  source: spp                  # TC aligns on single-point fixes of the same observations
  carrier: rtk
  lever_arm_m: [0.0, 0.4, 1.3]
  elevation_mask_deg: 15       # the scenario's mask
  # the simulated rover's code: 0.5 m noise + 1.5 m multipath (Gauss-Markov, 1 s) at zenith, / sin(el)
  sigma_zenith_m: 1.6
  doppler_sigma_m_s: 0.05
  clock_h0: 2.0e-19
  clock_h_2: 2.0e-20
  # The scenario's three 10 s outages (s after the first IMU sample): the trial has no rover
  # observations there already (the simulator removed them), so these windows remove nothing more;
  # listed so that report.json scores the drift and the re-fix across each of them.
  outages: [[420, 430], [880, 890], [1200, 1210]]
alignment:
  mode: static                 # the drive starts with 60 s standing
  static_span_s: 50.0
  heading_deg: 80.0            # the scenario's start heading (a MEMS IMU cannot gyrocompass)
smoother: {enabled: true}
output: {dir: ../out/urban-rtk, rate_hz: 10, plots: true}
