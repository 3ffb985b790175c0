"""Frame transforms out: :class:`rumpl_ros.pipeline.tf_frames.FrameTransform` -> ``tf2_msgs/TFMessage``.

``tf2_msgs`` is not on PyPI (``geometry_msgs/TransformStamped`` is): :func:`tf_message_available`
says whether the factory can build the message; the node publishes TF only where it can.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rumpl_ros.types import FrameTransform

from .factory import MessageFactory

__all__ = ["TF_MESSAGE", "tf_message_available", "transforms_to_tf_message"]

TF_MESSAGE = "tf2_msgs/msg/TFMessage"


def tf_message_available(factory: MessageFactory) -> bool:
    """Whether ``factory`` can build ``tf2_msgs/TFMessage``."""
    return factory.has(TF_MESSAGE)


def transforms_to_tf_message(transforms: Iterable[FrameTransform], stamp_ns: int, factory: MessageFactory) -> Any:
    """One ``tf2_msgs/TFMessage`` holding a ``geometry_msgs/TransformStamped`` per transform, all at ``stamp_ns``."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    out = []
    for t in transforms:
        msg = factory.new("geometry_msgs/msg/TransformStamped")
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.header.frame_id = t.parent_frame
        msg.child_frame_id = t.child_frame
        tr, q = msg.transform.translation, msg.transform.rotation
        tr.x, tr.y, tr.z = (float(v) for v in t.translation_m)
        q.x, q.y, q.z, q.w = (float(v) for v in t.rotation_xyzw)
        out.append(msg)
    return factory.new(TF_MESSAGE, transforms=out)
