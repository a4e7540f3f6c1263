# Streaming estimator: model, inputs, calibration, timeouts, eq. 11 smoothing.
# Read by fusion_poser_ros.runtime.settings.load_estimator_settings (typed; unknown keys are
# refused). Units: metres, seconds, Hz; angles in degrees here (radians inside the code).
# The rig (mountings, tracked point) must match the one that made the data: for evaluation
# on synthesized streams that is config/synth.yaml (a test holds the two equal).

model: ../models/fusion_poser.onnx   # relative to this file's folder
rate_hz: 30.0                    # model clock; the model's metadata must say the same
# Window offsets of model frames (paper eq. 1); must equal the model's. The pose of frame t
# is output once frame t + max(offset) is in: 6 frames = 200 ms lookahead at 30 Hz.
window_offsets: [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]

# Six IMUs (topic names as in docs/ros.md), mounting as in config/synth.yaml:
# sensor orientation = bone orientation * R(mounting_deg).
sites:
  head:        {topic: imu/head/data,        mounting_deg: [0.0, 0.0, 0.0]}
  pelvis:      {topic: imu/pelvis/data,      mounting_deg: [0.0, -90.0, 0.0]}
  left_wrist:  {topic: imu/left_wrist/data,  mounting_deg: [0.0, 0.0, 0.0]}
  right_wrist: {topic: imu/right_wrist/data, mounting_deg: [0.0, 0.0, 0.0]}
  left_leg:    {topic: imu/left_leg/data,    mounting_deg: [0.0, 90.0, 0.0]}
  right_leg:   {topic: imu/right_leg/data,   mounting_deg: [0.0, 90.0, 0.0]}

tracker:                         # head tracker pose: tracked point in the Head bone's frame
  topic: head_tracker/pose
  offset_m: [0.10, 0.0, 0.08]    # between the eyes (config/synth.yaml tracker.offset_m)
  mounting_deg: [0.0, 0.0, 0.0]

calibration:                     # starts by itself once every input has delivered
  pose: nominal                  # nominal: eq. 7 heading + configured mountings (any pose);
                                 # tpose: also measure sensor-to-bone rotations (hold T-pose)
                                 # npose: the same, arms hanging at the sides, palms in
  duration_s: 1.0                # as synth.yaml calibration_s (training's calibration)
  max_motion_deg: null           # "user moved" check; null = off (set e.g. 10 for tpose)
  max_tracker_motion_m: null     # e.g. 0.05 for tpose
  max_heading_spread_deg: 10.0   # RMS spread of per-frame eq. 7 estimates
  standing_height_m: null        # tracker height standing upright; null: measured at
                                 # calibration (for models that take it)

timeouts:
  max_wait_s: 0.05               # a model frame waits this long for a late sensor
  degraded_s: 0.1                # input older than this at a frame: degraded (names it)
  lost_s: 1.0                    # an IMU older than this: lost (pose withheld)
  clock_jump_s: 1.0              # stamps this far off a stream's clock: a clock jump

inputs:
  acceleration: specific_force   # REP-145 linear_acceleration (gravity included) | free
  gravity_mps2: 9.81
  unit_tolerance: 0.01           # quaternions with | |q| - 1 | above this are rejected
  max_acceleration_mps2: 160.0   # 16 g, the range of consumer accelerometers

# eq. 11 weight of the tracker-derived root against the velocity-integrated one. The paper
# uses 0.1; on our validation split (116 takes, realistic noise, shipped model) root error
# was 5.8 / 4.0 / 3.6 / 3.6 / 3.7 cm for 0.03 / 0.1 / 0.3 / 0.6 / 1.0 (docs/results.md).
# 0.3: as accurate as 0.6, smoother, and a smaller step when the tracker comes back.
smoothing_alpha: 0.3

# One rigid skeleton per user (runtime/rigid_body.py): every published form (BodyPose,
# TF, JointState through robot_description, markers) is FK of the orientations through
# these bones. positions: fit (P2's rotations, the bones of the `fit` groups turned to
# point at P1's joints), directions (the same bones along P1's own bone directions: less
# angle error and, with a bones_file, less error growth for other proportions, but more
# MPJPE on new people), fk (P2's rotations alone) or network (P1/P2 as predicted, not
# rigid). docs/results.md compares them.
skeleton:
  positions: fit
  # arms, legs: upper arms, forearms, thighs, shanks at P1's elbows, wrists, knees,
  # ankles; spine: lower back, chest and neck at P1's chest, neck and head; pelvis: the
  # hips' bone at P1's lower back. A spine of more segments than ours (HDM05's, CMU's, a
  # person's) bends where P2's rotations through fixed bones cannot follow: with spine
  # and pelvis the test split's source mean went 64.8 -> 62.7 mm (HDM05 87.6 -> 81.8, low
  # poses 116 -> 108), angle 12.2 -> 12.5 deg (docs/results.md, "The spine in the fit").
  fit: [arms, legs, spine, pelvis]
  bones: network                 # without a bone file: the network's reading of the body
                                 # at calibration | standing_height (default body, scaled)
  bones_file: null               # the user's measured bones, YAML joint -> [x, y, z] m
  # Lengths measured on the user with a tape, metres, set onto the bones above (the file's
  # or the network's reading): upper_arm, forearm, thigh, shank, shoulder_width,
  # hip_width (and torso, neck; bone_lengths.py says from which joint to which). The six
  # on the test split: source mean 62.7 -> 60.4 mm (HDM05 81.8 -> 75.7, CMU 61.5 -> 60.5),
  # validation unchanged (docs/results.md, "A tape measure"). E.g.
  # {upper_arm: 0.30, forearm: 0.26, thigh: 0.44, shank: 0.43, shoulder_width: 0.38,
  #  hip_width: 0.18}
  bone_lengths: {}
  # Sites whose bone takes its IMU's calibrated orientation instead of P2's. Head and
  # hands end a chain, so no position moves: on the validation split the joint angle
  # error went 13.9 -> 12.5 deg (low poses 27.3 -> 22.2), MPJPE unchanged. The shanks as
  # well: angle -0.4 deg more but MPJPE +0.7 mm (P1 places the ankles better than the
  # shin IMU's direction does). docs/results.md, "Measured orientations".
  measured: [head, left_wrist, right_wrist]

# Causal One Euro filter on the body-frame pose before the skeleton is made rigid
# (runtime/output_filter.py): cutoff = min_cutoff_hz + beta * speed (m/s, rad/s). Lower
# min_cutoff_hz is smoother and later, higher beta follows fast motion sooner
# (benchmarks/bench_filter.py, docs/results.md "Smoothing"). Off here (offline
# evaluation, the demo); on for live use in estimator_low_latency.yaml, with its setting.
output_filter:
  enabled: false
  min_cutoff_hz: 1.0
  beta: 2.0
  d_cutoff_hz: 1.0
  order: 1                       # stages in a row, each at order x the cutoff (same lag, less shake)
threads: 1                       # ONNX Runtime intra-op threads (0: its default)
# Average the network's pose with its pose of the user's mirror image (left and right
# swapped, one run of two windows; the network was trained with mirroring). Test split,
# shipped config: source mean 66.5 mm / 12.7 deg against 67.7 / 13.0 without, every lab
# and the low poses better, jitter -12 % (docs/results.md, "Mirror averaging").
mirror_average: true
