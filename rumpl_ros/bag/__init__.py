"""Bag tools: read and write rosbag2 MCAP bags, synthetic recordings, offline replay, live play/record.

ROS-free except :mod:`rumpl_ros.bag.live` (rclpy). Errors are
:class:`~rumpl_ros.bag.errors.BagError`, naming the file (and topic). See ``docs/bags.md``.

* :mod:`.reader` / :mod:`.writer`: context managers over rosbags (storage mcap, version 8).
* :mod:`.synthetic`: ``rumpl make-bag`` scenes with ground truth.
* :mod:`.replay`: the offline driver over ``LiftingSession`` (``rumpl eval``).
* :mod:`.openpose`: OpenPose JSON + Pose2Sim calibration -> bag (``rumpl convert``).
* :mod:`.live`: ``rumpl play`` / ``rumpl record``.
"""

from .errors import BagError
from .reader import BagMessage, BagReader, BagTopic, header_stamp_ns
from .writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagTopic", "BagWriter", "header_stamp_ns"]
