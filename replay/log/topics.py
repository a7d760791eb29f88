"""The log's topic names, one constant each: modules name topics through these, and
:data:`replay.log.types.TOPICS` gives each its message type, frame and QoS."""

RGB_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/depth/image_raw"
PREDICTED_DEPTH_TOPIC = "/camera/depth/predicted"   # monocular sessions: the network's depth
CAMERA_INFO_TOPIC = "/camera/color/camera_info"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
CMD_VEL_TOPIC = "/cmd_vel"
SLAM_ODOM_TOPIC = "/slam/odom"
SLAM_MAP_TOPIC = "/slam/map"
SLAM_STATUS_TOPIC = "/slam/status"
FRONTIERS_TOPIC = "/explore/frontiers"
GOAL_TOPIC = "/explore/goal"
MODE_TOPIC = "/explore/mode"
PLAN_TOPIC = "/plan"
GT_POSE_TOPIC = "/ground_truth/pose"
GT_MAP_TOPIC = "/ground_truth/map"
