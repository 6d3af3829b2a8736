# EKF, loosely coupled (GNSS position + velocity), 27 error states, on the sample drive.
# Same trial, IMU model and alignment as demo.yaml; only the filter differs:
#   27/29 states add turn-on biases and scale-factor errors (thesis eqs 4.13-4.17).
trial:
  novatel: [../sample_logs/receiver.gps, ../sample_logs/span.gps]
  adis: ../sample_logs/imu.adis
reference: trial
filter: {kind: ekf, coupling: lc, states: 27}
imu: {preset: adis16488}
gnss:
  source: bestpos             # TC aligns on single-point fixes of the same observations
  lever_arm_m: [0.0, 0.4, 1.3]
  # the sample receiver's error model, as in demo.yaml (sample_logs/scenario.yaml)
  vel_sigma_per_pos_sigma: 0.0424
  pos_error_tau_s: 1.0
  pos_error_correlated_fraction: 0.5

alignment: {mode: static}
output: {dir: ../demo_out/ekf_lc_27, rate_hz: 50, plots: true}
