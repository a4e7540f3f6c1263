# Virtual sensors: model rate, window, B-spline smoothing, sensor sites, noise profiles.
# Read by fusion_poser_ros.synth.settings.load_settings (typed; unknown keys are refused).
# Units: metres, seconds, Hz; angles in degrees here (radians inside the code).
# Bone frames are the canonical T-pose frames: x forward, y left, z up (skeleton.py).

rate_hz: 30.0                    # model rate (the paper: 30 Hz)
# Window of model frames t+f around the current frame t (paper eq. 1): 15 frames of past,
# 6 of lookahead = 200 ms at 30 Hz.
window_offsets: [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]
gravity_mps2: 9.81               # g = (0, 0, -9.81); at rest an accelerometer reads +9.81 up

spline:
  # Smoothing spline on every position trajectory; -6 dB at cutoff_hz (lam = 1/(h (2 pi fc)^4)).
  # Human motion lies mostly below 6-8 Hz; at 30 Hz output the gain at Nyquist (15 Hz) is 0.07.
  cutoff_hz: 8.0
  drop_held_frames: true         # CMU holds frames (06_02: 81 repeated): bridge them instead
  positions: spline              # ground-truth joint positions: spline | linear

# Sensor sites (paper sec. 3). point = along * (bone to its child) + offset_m.
# mounting_deg: rotation vector of the sensor axes in the bone frame (nominal strapping).
sites:
  head:                          # on the headset's front, above the eyes
    bone: Head
    offset_m: [0.09, 0.0, 0.11]
    mounting_deg: [0.0, 0.0, 0.0]
  pelvis:                        # sacrum, behind the pelvis; sensor z out of the skin (-x)
    bone: Hips
    offset_m: [-0.10, 0.0, 0.03]
    mounting_deg: [0.0, -90.0, 0.0]
  left_wrist:                    # back of the wrist (up when palms face down in the T-pose)
    bone: LeftHand
    offset_m: [0.0, 0.0, 0.025]
    mounting_deg: [0.0, 0.0, 0.0]
  right_wrist:
    bone: RightHand
    offset_m: [0.0, 0.0, 0.025]
    mounting_deg: [0.0, 0.0, 0.0]
  left_leg:                      # front of the shin, 40 % down the shank; z out of the skin (+x)
    bone: LeftLeg
    along: 0.4
    offset_m: [0.05, 0.0, 0.0]
    mounting_deg: [0.0, 90.0, 0.0]
  right_leg:
    bone: RightLeg
    along: 0.4
    offset_m: [0.05, 0.0, 0.0]
    mounting_deg: [0.0, 90.0, 0.0]

tracker:                         # head tracker (HMD): between the eyes, axes as the head's
  bone: Head
  offset_m: [0.10, 0.0, 0.08]
  mounting_deg: [0.0, 0.0, 0.0]

calibration_s: 1.0               # eq. 7 heading calibration averages the first second
# Eq. 9's heading of the body frame T(t): twist (the pelvis's twist about the vertical,
# defined lying down too; the shipped models since session 11) or forward (the paper's: the
# pelvis forward axis on the ground, degenerate lying on the back or front; HDM05's lying
# frames 171 -> 64 mm with twist, docs/results.md). Shards and models carry it.
heading: twist

# Body-shape augmentation (synth/body_shape.py): every take of `parts` also as
# `realisations` more shards, each on a random skeleton (overall size and seven bone
# groups, log-normal) with its own sensor-error draw. All Bandai files are one body; this
# is how the model sees others. 0: the takes as recorded only (`synth --body-shapes N`).
body_shapes:
  realisations: 0
  parts: [train]
  size_std: 0.06                 # stature, 6 % (about 4 % within a sex, 7 % across both)
  proportion_std: 0.05           # segment / stature ratios vary by 3-5 %
  speed_min: 1.0                 # each extra body also played at a random speed in
  speed_max: 1.0                 # [min, max], log-uniform (time warp; 1, 1: as recorded)
  recombine: 0.0                 # share of extra bodies that also carry the upper body
                                 # (spine, head, arms) of another take of the same part,
                                 # relative to the pelvis (synth/recombine.py); 0: none

profiles:
  clean: {}                      # no error of any kind

  # A consumer VR rig: BNO08x-class IMUs (game rotation vector, no magnetometer), an
  # ICM-20948-class accelerometer, a lighthouse / inside-out head tracker, BLE links.
  realistic:
    # Game rotation vector has no absolute heading: each session's IMU world is turned by
    # an unknown yaw against the tracker's world (what eq. 7 calibrates).
    imu_world_yaw_deg: 180.0
    # Residual sensor-to-bone error after T-pose calibration: a few degrees per sensor per
    # session (no single datasheet number exists). RMS rotation angle.
    mounting_error_deg: 3.0
    # CEVA BNO080/BNO085 datasheet 1000-3927, game rotation vector: dynamic error 2.5 deg,
    # static 1.5 deg (roll/pitch). Dynamic, since the people move. Correlation time 2 s is an
    # assumption (order of an AHRS filter's tilt-correction time constant), not a datasheet number.
    orientation_tilt_deg: 2.5
    orientation_tilt_tau_s: 2.0
    # BNO080/BNO085 datasheet 1000-3927, game rotation vector: heading drift 0.5 deg/min.
    heading_drift_deg_per_min: 0.5
    # Xsens MTi-1 series datasheet/manual: gyroscope noise density 0.007 deg/s/sqrt(Hz).
    gyro_noise_dps_rthz: 0.007
    # TDK InvenSense ICM-20948 datasheet DS-000189: accelerometer noise 230 ug/sqrt(Hz).
    acc_noise_ug_rthz: 230.0
    acc_bandwidth_hz: null       # null: half the model rate (the sensor low-passes its output)
    # BNO080/BNO085 datasheet 1000-3927: accelerometer accuracy 0.3 m/s^2 (after its dynamic
    # calibration); used as the RMS magnitude of a constant per-session bias vector.
    acc_bias_mps2: 0.3
    # Head tracker. Niehorster, Li & Lappe 2017, "The accuracy and precision of position and
    # orientation tracking in the HTC Vive virtual reality system for scientific research",
    # i-Perception 8(3), doi:10.1177/2041669517708205: precision high (sub-millimetre jitter
    # when tracked), offsets change when tracking is briefly lost. Bauer, Lienhart & Jost 2021,
    # Sensors 21(5):1622 (Vive Pro): readings reproducible within a few millimetres.
    # Kulozik & Jarrasse 2024, arXiv:2409.01947 (inside-out VIVE Ultimate Tracker): precision
    # 4.98 +- 4 mm. 1 mm per axis sits between lighthouse and inside-out trackers.
    tracker_jitter_m: 0.001
    tracker_orientation_jitter_deg: 0.1   # assumption (no measured number found)
    # Sansone et al. 2021, "Robustness and static-positional accuracy of the SteamVR 1.0
    # virtual reality tracking system", Virtual Reality, doi:10.1007/s10055-021-00584-5:
    # accuracy 0.5 +- 0.2 cm in the floor plane, 1.7 +- 1.2 cm vertically, and a random
    # offset at every acquisition. Used as per-session offsets (std): the vertical one is a
    # floor-height error that biases head height.
    tracker_offset_xy_m: 0.005
    tracker_floor_offset_m: 0.017
    # Tracking loss of a fraction of a second (Niehorster 2017 observed brief
    # losses). Rate is an assumption: one loss every 30 s.
    tracker_dropouts_per_min: 2.0
    tracker_dropout_s: [0.1, 0.5]
    # Timing: per-sensor clock offset and jitter of a few milliseconds;
    # a BLE link delivers samples on a connection interval of >= 7.5 ms (Bluetooth Core spec).
    clock_offset_ms: 5.0
    timing_jitter_ms: 2.0
    packet_loss: 0.01            # assumption: 1 % of IMU samples lost (radio link)
