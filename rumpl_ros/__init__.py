"""rumpl_ros: ray-based universal multi-view 3D human pose lifting for ROS 2.

The package is split into a ROS-free core (``geometry``, ``skeleton``, ``synth``,
``model``, ``pipeline``, ``bag``, ``evaluation``) and two thin drivers over it:
the live ``node`` (the only module that imports rclpy) and the offline bag replay.
"""

__all__ = ["__version__"]

__version__ = "0.1.0"
