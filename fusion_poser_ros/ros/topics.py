"""Default topic and frame names of the rig and the estimator (docs/ros.md), in one place.

Relative names resolve in the node's namespace, so several bodies run side by side under
namespaces; every name is remappable (``--ros-args -r``). Bags store fully qualified names
(``/imu/head/data``): ``absolute`` gives a name as a bag holds it (root namespace).

No ROS import here: the bag tools read and write bags without rclpy, by type names.
"""

from __future__ import annotations

from .. import skeleton

TRACKING_FRAME = "tracking"            # the head tracker's world frame, z up
HEAD_TRACKER_POSE = "head_tracker/pose"   # geometry_msgs/PoseStamped in TRACKING_FRAME
TF = "/tf"
DIAGNOSTICS = "/diagnostics"

# Estimator outputs.
BODY_POSE = "body/pose"                        # fusion_poser_ros/BodyPose
BODY_JOINT_STATES = "body/joint_states"        # sensor_msgs/JointState
BODY_MARKERS = "body/markers"                  # visualization_msgs/MarkerArray
BODY_SENSOR_STATUS = "body/sensor_status"      # fusion_poser_ros/SensorStatusArray
BODY_ROBOT_DESCRIPTION = "body/robot_description"   # std_msgs/String (latched URDF)

# Ground truth from the mocap player (or an optical system): flat TF per joint.
GT_PREFIX = "gt/"
GT_MARKERS = "gt/markers"


def imu_topic(site: str) -> str:
    """sensor_msgs/Imu of one site (REP-145)."""
    return f"imu/{site}/data"


def imu_frame(site: str) -> str:
    return f"imu_{site}"


IMU_TOPICS = {site: imu_topic(site) for site in skeleton.SENSOR_SITES}
INPUT_TOPICS = (*IMU_TOPICS.values(), HEAD_TRACKER_POSE)


def body_name(body_id: str) -> str:
    """One body's name, body_<id>: its frame prefix, marker namespace and default user."""
    return f"body_{body_id}"


def body_prefix(body_id: str) -> str:
    """Frame prefix of one body's joints (REP-155 style): body_<id>/."""
    return body_name(body_id) + "/"


def gt_frame(joint: str, prefix: str = GT_PREFIX) -> str:
    """TF child frame of one ground-truth joint (parent: TRACKING_FRAME), e.g. gt/Hips."""
    return prefix + joint


def absolute(topic: str) -> str:
    """A topic name as the root namespace resolves it (and as bags store it)."""
    return topic if topic.startswith("/") else "/" + topic


# ROS message types (rosidl names, as bags and rosbags' typestore spell them).
IMU_TYPE = "sensor_msgs/msg/Imu"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY_TYPE = "geometry_msgs/msg/PoseArray"
TF_TYPE = "tf2_msgs/msg/TFMessage"
BODY_POSE_TYPE = "fusion_poser_ros/msg/BodyPose"
SENSOR_STATUS_TYPE = "fusion_poser_ros/msg/SensorStatusArray"

GROUND_TRUTH_TOPICS = (TF,)
OUTPUT_TOPICS = (BODY_POSE, BODY_JOINT_STATES, BODY_MARKERS, BODY_SENSOR_STATUS, DIAGNOSTICS)
# What `fusion-poser bag record` records by default: the rig's inputs, ground truth, and
# the estimator's outputs with its latched URDF (a bag played back shows the body model).
RECORD_TOPICS = (*INPUT_TOPICS, *GROUND_TRUTH_TOPICS, *OUTPUT_TOPICS, BODY_ROBOT_DESCRIPTION)

TOPIC_TYPES: dict[str, str] = {
    **{t: IMU_TYPE for t in IMU_TOPICS.values()},
    HEAD_TRACKER_POSE: POSE_STAMPED_TYPE,
    TF: TF_TYPE,
    BODY_POSE: BODY_POSE_TYPE,
    BODY_JOINT_STATES: "sensor_msgs/msg/JointState",
    BODY_MARKERS: "visualization_msgs/msg/MarkerArray",
    BODY_SENSOR_STATUS: SENSOR_STATUS_TYPE,
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    BODY_ROBOT_DESCRIPTION: "std_msgs/msg/String",
    GT_MARKERS: "visualization_msgs/msg/MarkerArray",
}
