# Real car drive (rtklibexplorer GNSS_IMU, 2025-07-08) with the dataset's *nominal* values only,
# the starting point of `insgnss calibrate` (docs/calibration.md):
#   insgnss calibrate configs/rtklibexplorer-drive-nominal.yaml
#   insgnss process out/rtklibexplorer-drive-nominal-calibrate/calibrated.yaml   (from the repository root)
# Compared with configs/rtklibexplorer-drive.yaml (hand-tuned on the same drive, docs/real-data-lc.md):
# the README mounting without the measured misalignment, no IMU time offset, no GNSS velocity
# latency and the ADIS16488 data-sheet noise. The filter settings (states, constraints,
# alignment) are the same.
trial:
  imu_text: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/imu_1934.csv, format: rtklibexplorer}
  gnss_text: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/gnss_1934_sf.pos, format: rtklib-pos}
  reference_file: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/gnss_1934_sf.pos, format: rtklib-pos}
reference: trial
filter: {kind: ekf, coupling: lc, states: 27}
imu:
  preset: adis16488        # data-sheet noise (ARW/VRW of the preset)
  # README: IMU (180, 0, 180) deg in forward-right-down = a 90 deg yaw in this project's
  # right-forward-up body frame; no misalignment
  mounting_rpy_deg: [0.0, 0.0, 90.0]
  time_offset_s: 0.0
gnss:
  source: text
  lever_arm_m: [-0.05, 0.0, 0.0]   # README offsets: antenna 5 cm left of the IMU
  velocity_latency_s: 0.0
alignment: {mode: static, static_span_s: 30.0, min_speed_m_s: 3.0}
constraints:
  nhc: {enabled: true, rate_hz: 5, sigma_m_s: 0.05, sigma_vertical_m_s: 0.2, min_speed_m_s: 2.0}
  zupt: {enabled: true}
output: {dir: ../out/rtklibexplorer-drive-nominal-calibrate, rate_hz: 50, plots: true}
