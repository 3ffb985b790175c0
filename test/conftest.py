"""Test-wide setup: keep ROS traffic private to this test run and on loopback.

Environment (set once, in ``pytest_configure``, before any test can call
``rclpy.init``; subprocesses started by tests inherit it):

* ``ROS_DOMAIN_ID`` in 1..100, derived from the pytest process id, so two test
  runs on one machine (or a developer's live ROS graph on domain 0) do not see
  each other's topics. ``RUMPL_TEST_ROS_DOMAIN_ID`` overrides it.
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with no static peers: discovery
  stays on loopback. The deprecated ``ROS_LOCALHOST_ONLY`` is removed so Jazzy's
  rmw does not warn about both being set.
* ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp``: the only rmw the PyPI wheels ship.

``interface_prefix`` (session) builds the ``yolo_msgs`` / ``hri_msgs`` rclpy
interface packages once per machine (cached under
:func:`msg_adapters.interface_build.default_cache_dir`; the first build takes
1-1.5 min) and skips, with the reason, where the build cannot run; it fails where
the build runs and breaks. The packages are used from a subprocess started with
``msg_adapters.interface_build.interface_environment(prefix, Path(sys.prefix))``.

Deeper ``conftest.py`` files add their own fixtures; keep this one generic.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

#: Domain ids used for test runs; 0 (the ROS default) is avoided on purpose.
DOMAIN_ID_RANGE = range(1, 101)


def _test_domain_id() -> int:
    override = os.environ.get("RUMPL_TEST_ROS_DOMAIN_ID")
    if override:
        value = int(override)
        if value not in DOMAIN_ID_RANGE:
            raise pytest.UsageError(f"RUMPL_TEST_ROS_DOMAIN_ID={value} is outside 1..100")
        return value
    return DOMAIN_ID_RANGE.start + os.getpid() % len(DOMAIN_ID_RANGE)


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_DOMAIN_ID"] = str(_test_domain_id())
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_STATIC_PEERS"] = ""
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """The ROS domain id this test run uses (also in ``os.environ``)."""
    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture
def rclpy_context(ros_domain_id: int) -> Iterator[Any]:
    """A fresh, initialised ``rclpy.context.Context``; shut down after the test.

    Pass it on as ``context=`` to ``rclpy.create_node`` and executors. rclpy is
    imported here, not at module level, so tests that never touch ROS do not
    pay for it (and fail loudly, rather than skip, if it is missing).
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        if context.ok():
            rclpy.shutdown(context=context)


def built_interface_prefix() -> Path:
    """Install prefix of the built interface packages; ``pytest.skip`` / ``pytest.fail`` with the reason."""
    from msg_adapters.errors import InterfaceBuildError, InterfaceBuildUnavailableError
    from msg_adapters.interface_build import build_interface_packages, default_cache_dir

    try:
        return build_interface_packages(default_cache_dir(), Path(sys.prefix))
    except InterfaceBuildUnavailableError as exc:
        reason = f"yolo_msgs / hri_msgs cannot be built here: {exc}"
        warnings.warn(reason, stacklevel=2)  # in the default summary too, not only under ``pytest -rs``
        pytest.skip(reason)
    except InterfaceBuildError as exc:
        pytest.fail(f"yolo_msgs / hri_msgs build failed: {exc}")


def built_tf_interface_prefix() -> Path:
    """Install prefix of the built ``tf2_msgs`` (TFMessage) package; ``pytest.skip`` / ``pytest.fail``."""
    from msg_adapters.definitions import TF_PACKAGES
    from msg_adapters.errors import InterfaceBuildError, InterfaceBuildUnavailableError
    from msg_adapters.interface_build import build_interface_packages, default_cache_dir

    workspace = default_cache_dir().with_name(default_cache_dir().name + "_tf2")
    try:
        return build_interface_packages(workspace, Path(sys.prefix), packages=TF_PACKAGES)
    except InterfaceBuildUnavailableError as exc:
        reason = f"tf2_msgs cannot be built here: {exc}"
        warnings.warn(reason, stacklevel=2)
        pytest.skip(reason)
    except InterfaceBuildError as exc:
        pytest.fail(f"tf2_msgs build failed: {exc}")


@pytest.fixture(scope="session")
def tf_interface_prefix() -> Path:
    """Install prefix holding rclpy ``tf2_msgs`` (built once, cached beside the yolo / hri build)."""
    return built_tf_interface_prefix()


@pytest.fixture(scope="session")
def interface_prefix() -> Path:
    """Install prefix holding rclpy ``yolo_msgs`` and ``hri_msgs`` (built once, cached)."""
    return built_interface_prefix()


@pytest.fixture(scope="session")
def lifter_model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model; where none is shipped, a zero-correction export (output == robust triangulation).

    The zero-correction model is a real TorchScript export of the real network with
    its correction head zeroed (``rumpl_ros.bag.models.zero_correction_model``).
    """
    from rumpl_ros import resources

    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        from rumpl_ros.bag.models import zero_correction_model

        return zero_correction_model(tmp_path_factory.mktemp("model") / "zero_correction.ts")
