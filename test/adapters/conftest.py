"""Fixtures for the message adapter tests: factories, a rosbags typestore, built interface packages.

``interface_prefix`` builds the ``yolo_msgs`` / ``hri_msgs`` rclpy packages once
per machine (cached under :func:`msg_adapters.interface_build.default_cache_dir`)
and skips, with the reason, where the build cannot run (fails where it runs and
breaks). Other test folders (the node test) can reuse it by moving
:func:`built_interface_prefix` and the fixture into ``test/conftest.py``.

This folder is ``test/adapters``, not ``test/msg_adapters``: ``test/`` is on
``sys.path`` under pytest (it has a conftest and no ``__init__``), so a folder
named ``msg_adapters`` there would shadow the real package as a namespace package.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

from msg_adapters import RclpyTypes, RosbagsTypes, make_typestore
from msg_adapters.errors import InterfaceBuildError, InterfaceBuildUnavailableError
from msg_adapters.interface_build import build_interface_packages, default_cache_dir


def built_interface_prefix() -> Path:
    """Install prefix of the built interface packages; ``pytest.skip`` / ``pytest.fail`` with the reason."""
    try:
        return build_interface_packages(default_cache_dir(), Path(sys.prefix))
    except InterfaceBuildUnavailableError as exc:
        pytest.skip(f"yolo_msgs / hri_msgs cannot be built here: {exc}")
    except InterfaceBuildError as exc:
        pytest.fail(f"yolo_msgs / hri_msgs build failed: {exc}")


@pytest.fixture(scope="session")
def interface_prefix() -> Path:
    """Install prefix holding rclpy ``yolo_msgs`` and ``hri_msgs`` (built once, cached)."""
    return built_interface_prefix()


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
