"""Fixtures for the message adapter tests: factories and a rosbags typestore.

The built interface packages (``interface_prefix``) come from ``test/conftest.py``,
shared with the live-node tests.

This folder is ``test/adapters``, not ``test/msg_adapters``: ``test/`` is on
``sys.path`` under pytest (it has a conftest and no ``__init__``), so a folder
named ``msg_adapters`` there would shadow the real package as a namespace package.
"""

from __future__ import annotations

from typing import Any

import pytest

from msg_adapters import RclpyTypes, RosbagsTypes, make_typestore


@pytest.fixture(scope="session")
def typestore() -> Any:
    """ROS 2 Jazzy rosbags typestore with yolo_msgs and hri_msgs registered."""
    return make_typestore()


@pytest.fixture(scope="session")
def rosbags_types(typestore: Any) -> RosbagsTypes:
    return RosbagsTypes(typestore)


@pytest.fixture(scope="session")
def rclpy_types() -> RclpyTypes:
    return RclpyTypes()
