# UKF, loosely coupled (GNSS position + velocity), 15 error states, on the sample drive.
# Same trial, IMU model and alignment as demo.yaml; only the filter differs:
#   sigma points with alpha 0.5, beta 2, kappa 0 (thesis §3.3.3; alpha as chosen in Table 5.5).
trial:
  novatel: [../sample_logs/receiver.gps, ../sample_logs/span.gps]
  adis: ../sample_logs/imu.adis
reference: trial
filter:
  kind: ukf
  coupling: lc
  states: 15
  ukf: {alpha: 0.5, beta: 2.0, kappa: 0.0}
imu: {preset: adis16488}
gnss:
  source: bestpos
  lever_arm_m: [0.0, 0.4, 1.3]
  # the sample receiver's error model, as in demo.yaml (sample_logs/scenario.yaml)
  vel_sigma_per_pos_sigma: 0.0424
  pos_error_tau_s: 1.0
  pos_error_correlated_fraction: 0.5
alignment: {mode: static}
output: {dir: ../demo_out/ukf_lc_15, rate_hz: 50, plots: true}
