# Real car drive (rtklibexplorer GNSS_IMU, 2025-07-08): low-cost IMU at 100 Hz + 4 Hz RTK (.pos).
# The RTK solution is both the GNSS input and the reference; outage studies drop GNSS epochs and
# score the drift against the held-back fixes:
#   insgnss process configs/rtklibexplorer-drive.yaml --set 'gnss.outages={first_s: 60, every_s: 60, length_s: 10}'
#   insgnss process configs/rtklibexplorer-drive.yaml --set 'gnss.outages={first_s: 60, every_s: 60, length_s: 30}'
# Paths resolve against this file's folder (the data sit in ../../shared/data beside the checkout).
trial:
  imu_text: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/imu_1934.csv, format: rtklibexplorer}
  gnss_text: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/gnss_1934_sf.pos, format: rtklib-pos}
  reference_file: {path: ../../shared/data/rtklibexplorer-gnss-imu/drive_0708/gnss_1934_sf.pos, format: rtklib-pos}
reference: trial
filter: {kind: ekf, coupling: lc, states: 27}
imu:
  preset: adis16488
  # Noise measured on the drive's static start (engine running): gyro 0.09–2.4 deg/s and accel
  # 0.07–0.14 m/s^2 per 100 Hz sample, i.e. ARW 0.5–14 deg/sqrt(h), VRW 0.4–0.8 m/s/sqrt(h) —
  # vibration, far above the 0.0038 deg/s/sqrt(Hz) / 70 ug/sqrt(Hz) of the dataset's own config.
  arw_deg_rt_h: 8.0
  vrw_m_s_rt_h: 0.6
  # IMU axes → vehicle axes. Base (180, 0, 180) deg in forward-right-down (dataset README) is a
  # 90 deg yaw in this project's right-forward-up body frame; the misalignment (pitch -6.79 deg,
  # yaw ~5 deg) was measured from the drive itself: median body-frame velocity direction.
  mounting_rpy_deg: [-6.79, 0.0, 94.6]
  # IMU time tags lag the GNSS time by ~0.25 s (logger latency): the offset that best matches the
  # IMU's forward/lateral specific force and yaw rate to those of the RTK positions (differenced).
  time_offset_s: -0.25
gnss:
  source: text
  lever_arm_m: [-0.05, 0.0, 0.0]   # antenna 5 cm left of the IMU (README offsets)
  # RTKLIB's velocity lags its own position by 0.125 s (its kinematic filter): position differences
  # match the reported velocity best 0.125 s later (RMS 0.03 m/s there, 0.10 m/s at the tag)
  velocity_latency_s: 0.125
alignment: {mode: static, static_span_s: 30.0, min_speed_m_s: 3.0}
constraints:
  # lateral body velocity of the RTK-aided solution: 0.03 m/s RMS; the vertical row is broken by
  # suspension pitch (braking, bumps), hence its larger σ
  nhc: {enabled: true, rate_hz: 5, sigma_m_s: 0.05, sigma_vertical_m_s: 0.2, min_speed_m_s: 2.0}
  # stops (IMU-detected, also inside outages): 197-205 s, 261-264 s and the final 20 s
  zupt: {enabled: true}
output: {dir: ../out/rtklibexplorer-drive, rate_hz: 50, plots: true}
