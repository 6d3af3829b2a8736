# The config `make demo` runs: EKF, loosely coupled, 15 error states, on the bundled sample drive.
# Other variants are a --set away, e.g.
#   insgnss process configs/demo.yaml --set filter.states=27
#   insgnss process configs/demo.yaml --set 'gnss.outages={first_s: 90, every_s: 60, length_s: 10}'
trial:                       # converted on first use, cached by input hashes in output.dir/.cache
  novatel: [../sample_logs/receiver.gps, ../sample_logs/span.gps]
  adis: ../sample_logs/imu.adis
reference: trial             # the trial's /reference (the sample's INSPVAX = truth)
filter:
  kind: ekf
  coupling: lc
  states: 15                 # 15 or 27 (lc); 17 or 29 (tc)
  # consider_scale_factors: true   # 15/17 states: scale factors kept in P, never estimated (Schmidt)
imu:
  preset: adis16488          # noise and bias model; any key can be overridden (arw_deg_rt_h, ...)
gnss:
  source: bestpos            # bestpos | spp | text
  lever_arm_m: [0.0, 0.4, 1.3]   # antenna in the body frame: x right, y forward, z up
  # The sample receiver's error model (sample_logs/scenario.yaml): code 0.5 m + multipath 0.5 m
  # (Gauss-Markov, tau 1 s) at zenith, Doppler 0.03 m/s. BESTVEL carries no sigma: take the
  # BESTPOS sigma (same satellites, same DOP) times 0.03 / hypot(0.5, 0.5).
  vel_sigma_per_pos_sigma: 0.0424
  pos_error_tau_s: 1.0       # multipath correlation time
  pos_error_correlated_fraction: 0.5   # multipath share of the code error variance
alignment:
  mode: static               # level on the first 60 s, heading from GNSS velocity
output:
  dir: ../demo_out/ekf_lc_15
  rate_hz: 50
  plots: true
