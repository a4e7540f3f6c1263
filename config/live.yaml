# The live rig: which serial port carries which IMU, and where the head pose comes from.
# Read by fusion_poser_ros.drivers.settings.load_live_settings (typed; unknown keys are
# refused, naming this file and the key). One serial_driver node runs per entry of
# `drivers` (ros2 run fusion_poser_ros serial_driver --ros-args -p config:=<this file>
# -p driver:=<name>). Protocols: docs/serial_protocols.md. Units: SI; angles in degrees.
# Every site of the skeleton (head, pelvis, left_wrist, right_wrist, left_leg, right_leg)
# must be served by exactly one sensor below.

body_id: "1"                     # frames are prefixed body_<id> (docs/ros.md)
tracking_frame: tracking         # the head tracker's world frame, z up
# Relative to this file's folder; its site topics must match the topics published here.
# The low-latency model: a pose as soon as its own frame is in.
estimator_config: estimator_low_latency.yaml

head_tracker:
  source: topic                  # topic: geometry_msgs/PoseStamped | tf: a frame on /tf
  topic: head_tracker/pose       # for source: topic
  tf_parent: tracking            # for source: tf, the pose of tf_child in tf_parent
  tf_child: hmd

# Per driver:
#   name       node name (letters, digits, _), also what `-p driver:=` selects
#   port       serial device (a /dev/serial/by-id/... link survives re-plugging)
#   baud       line rate; USB CDC boards ignore it
#   protocol   xbus (Xsens MTi, MTData2) | bno08x_rvc (BNO080/085/086 in UART-RVC mode)
#              | text ($FPIMU lines from a board aggregating several IMUs)
#   sensors    sensor id on this port -> {site, topic, frame_id}; xbus and bno08x_rvc
#              carry one sensor, id 0; text boards use the id of their lines.
#              topic default imu/<site>/data, frame_id default imu_<site>
#   orientation_stddev_deg, acceleration_stddev_mps2
#              1-sigma of the sensor profile -> covariance diagonals; null = unknown
#              (covariances all zeros, REP-145)
#   clock_wrap_ticks  where the sensor clock wraps, in its ticks; null = the protocol's
#              default (text 2^32 us; bno08x_rvc 256 frames). xbus: SampleTimeFine wraps
#              at 2^32 on the MTi 1-/600-series but DAILY (864000000) on the MTi 10- and
#              100-series (MTi-10/20/30, MTi-100/200/300, MTi-G-700/710); null follows the
#              device (the family it reports, or its clock: ~/status clock_wrap_source);
#              set the value to fix it from the start (docs/serial_protocols.md)
#   use_sensor_clock  true: stamps from the sensor clock (offset and drift fitted);
#              false: arrival time
#   gravity_mps2  added back to free acceleration (Xsens FreeAcceleration) so the topic
#              carries REP-145 specific force
#   reopen_s   retry period (s) while the port is missing or failing
drivers:
  - name: xsens_pelvis
    port: /dev/ttyUSB0
    baud: 921600                 # as set on the MTi (MT Manager); factory default 115200
    protocol: xbus
    sensors:
      0: {site: pelvis}
    orientation_stddev_deg: 1.0  # MTi-630 class: heading ~1 deg, roll/pitch ~0.2 deg
    acceleration_stddev_mps2: 0.05
    clock_wrap_ticks: null       # MTi-630: 2^32. An MTi 10/100-series wraps daily: 864000000
    use_sensor_clock: true
    gravity_mps2: 9.81
    reopen_s: 1.0

  - name: bno_head
    port: /dev/ttyUSB1
    baud: 115200                 # fixed by the BNO08x in UART-RVC mode
    protocol: bno08x_rvc
    sensors:
      0: {site: head}
    orientation_stddev_deg: 2.0  # game rotation vector class; no magnetometer in RVC
    acceleration_stddev_mps2: 0.3

  - name: limb_board
    port: /dev/ttyACM0
    baud: 115200
    protocol: text
    sensors:
      0: {site: left_wrist}
      1: {site: right_wrist}
      2: {site: left_leg}
      3: {site: right_leg}
    orientation_stddev_deg: null # unknown
    acceleration_stddev_mps2: null
