"""ROS message adapters: 2D keypoint messages in, 3D skeleton messages out (see ``docs/messages.md``).

Inputs (-> :class:`rumpl_ros.types.Detections2D`, registry :data:`INPUT_ADAPTERS`):
``yolo`` (``yolo_msgs/DetectionArray``), ``hri_skeleton2d`` (``hri_msgs/Skeleton2D``),
``keypoints_cloud`` (structured ``sensor_msgs/PointCloud2`` in pixels).

Outputs (:class:`rumpl_ros.types.SkeletonFrame` ->, registry :data:`OUTPUT_ADAPTERS`):
``skeleton_cloud`` (structured ``PointCloud2``), ``markers`` (RViz ``MarkerArray``),
``yolo3d`` (``yolo_msgs/DetectionArray`` with ``keypoints3d``).

Adapters read any object with the message's fields (duck typing) and build
messages through a :class:`MessageFactory` (:class:`RclpyTypes` or
:class:`RosbagsTypes`). Nothing here imports rclpy until :class:`RclpyTypes` is used.
"""

from .definitions import CUSTOM_PACKAGES, make_typestore, message_definitions, msg_directory, register_custom_types
from .errors import (
    AdapterError,
    InterfaceBuildError,
    InterfaceBuildUnavailableError,
    MessageTypeUnavailableError,
    UnknownAdapterError,
)
from .factory import MessageFactory, RclpyTypes, RosbagsTypes
from .inputs import (
    INPUT_ADAPTERS,
    InputAdapter,
    body_id_from_topic,
    detections2d_to_keypoints_cloud,
    detections2d_to_skeleton2d,
    detections2d_to_yolo,
    get_input_adapter,
    hri_skeleton2d_to_detections2d,
    keypoints_cloud_to_detections2d,
    yolo_to_detections2d,
)
from .layout import (
    POINT_DTYPE,
    POINT_FIELDS,
    POINT_STEP,
    UNCERTAINTY_FIELDS,
    UNCERTAINTY_POINT_DTYPE,
    UNCERTAINTY_POINT_STEP,
    SkeletonPoints,
    read_skeleton_points,
)
from .outputs import (
    DEFAULT_MARKER_LIFETIME_NS,
    OUTPUT_ADAPTERS,
    OutputAdapter,
    delete_all_markers,
    get_output_adapter,
    joint_covariances,
    person_color,
    pointcloud2_to_skeleton_frame,
    skeleton_frame_to_markers,
    skeleton_frame_to_pointcloud2,
    skeleton_frame_to_yolo3d,
    yolo3d_to_skeleton_frame,
)

__all__ = [
    "CUSTOM_PACKAGES",
    "DEFAULT_MARKER_LIFETIME_NS",
    "INPUT_ADAPTERS",
    "OUTPUT_ADAPTERS",
    "POINT_DTYPE",
    "POINT_FIELDS",
    "POINT_STEP",
    "UNCERTAINTY_FIELDS",
    "UNCERTAINTY_POINT_DTYPE",
    "UNCERTAINTY_POINT_STEP",
    "AdapterError",
    "InputAdapter",
    "InterfaceBuildError",
    "InterfaceBuildUnavailableError",
    "MessageFactory",
    "MessageTypeUnavailableError",
    "OutputAdapter",
    "RclpyTypes",
    "RosbagsTypes",
    "SkeletonPoints",
    "UnknownAdapterError",
    "body_id_from_topic",
    "delete_all_markers",
    "detections2d_to_keypoints_cloud",
    "detections2d_to_skeleton2d",
    "detections2d_to_yolo",
    "get_input_adapter",
    "get_output_adapter",
    "hri_skeleton2d_to_detections2d",
    "joint_covariances",
    "keypoints_cloud_to_detections2d",
    "make_typestore",
    "message_definitions",
    "msg_directory",
    "person_color",
    "pointcloud2_to_skeleton_frame",
    "read_skeleton_points",
    "register_custom_types",
    "skeleton_frame_to_markers",
    "skeleton_frame_to_pointcloud2",
    "skeleton_frame_to_yolo3d",
    "yolo3d_to_skeleton_frame",
    "yolo_to_detections2d",
]
