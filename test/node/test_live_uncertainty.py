"""The live node with a model that predicts each joint's covariance (real rclpy / Fast DDS on loopback):
the skeleton cloud has the uncertainty fields, never NaN, and the markers size spheres by sigma."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from node_scenario import camera_info_msg, known_motion, rig
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from test_lifter_node import FPS, QOS, Player, _params
from uncertainty_helpers import export_uncertainty_model

from msg_adapters import UNCERTAINTY_POINT_DTYPE, RclpyTypes, pointcloud2_to_skeleton_frame
from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.node import LifterNode
from rumpl_ros.node_settings import GLOBAL_PARAMETERS, settings_from_values

SPHERE = 2


def test_marker_size_by_sigma_parameter(tmp_path: Path) -> None:
    spec = {s.name: s for s in GLOBAL_PARAMETERS}["output.marker_size_by_sigma"]
    assert spec.default == 0.0 and spec.live and spec.range == (0.0, 10.0) and "sigma" in spec.description
    calib = tmp_path / "rig.yaml"
    save_cameras_yaml(rig(2), calib)
    base = {"cameras": ["cam0", "cam1"], "calibration_file": str(calib), "cam0.keypoints_topic": "/a",
            "cam1.keypoints_topic": "/b"}
    assert settings_from_values(base).marker_size_by_sigma == 0.0
    assert settings_from_values({**base, "output.marker_size_by_sigma": 2.0}).marker_size_by_sigma == 2.0
    with pytest.raises(ValueError, match=r"output\.marker_size_by_sigma"):
        settings_from_values({**base, "output.marker_size_by_sigma": -1.0})


def test_node_publishes_uncertainty(rclpy_context: Any, tmp_path: Path) -> None:
    frames = 20
    cams = rig(3)
    calib = tmp_path / "rig.yaml"
    save_cameras_yaml(cams, calib)
    model = export_uncertainty_model(tmp_path / "head.ts")
    player = Player(rclpy_context, cams, known_motion(frames, FPS))
    params = [*_params(calib, model, cams), Parameter("output.markers_topic", value="/rumpl_test_unc/markers"),
              Parameter("output.marker_size_by_sigma", value=2.0)]
    lifter = LifterNode(context=rclpy_context, parameter_overrides=params)
    listener = rclpy.create_node("rumpl_test_unc_listener", context=rclpy_context)
    factory = RclpyTypes()
    clouds: list[Any] = []
    markers: list[Any] = []
    listener.create_subscription(factory.message_class("sensor_msgs/msg/PointCloud2"), "/rumpl_test/skeletons",
                                 clouds.append, QOS)
    listener.create_subscription(factory.message_class("visualization_msgs/msg/MarkerArray"),
                                 "/rumpl_test_unc/markers", markers.append, QOS)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in (player.node, lifter, listener):
        ex.add_node(n)
    try:
        end = time.monotonic() + 10
        while not player.matched() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert player.matched(), "keypoint subscriptions of the lifter node were not discovered"
        for _ in range(3):
            for cam in cams:
                player.info_pubs[cam.name].publish(camera_info_msg(player.factory, cam, 0))
            ex.spin_once(timeout_sec=0.05)
        player.node.create_timer(1.0 / FPS, player.tick)
        end = time.monotonic() + frames / FPS + 8
        while time.monotonic() < end and (player.frame < frames or len(clouds) < frames * 0.8
                                          or len(markers) < frames * 0.8):
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        for n in (player.node, lifter, listener):
            n.destroy_node()
    assert len(clouds) >= frames * 0.8 and len(markers) >= frames * 0.8
    for msg in clouds:
        assert msg.point_step == 56 and [f.name for f in msg.fields][6:] == [  # (the lifter's: views last)
            "sigma_m", "cov_xx", "cov_yy", "cov_zz", "cov_xy", "cov_xz", "cov_yz", "views"]
        names = list(UNCERTAINTY_POINT_DTYPE.names)
        dtype = np.dtype({"names": names, "formats": [UNCERTAINTY_POINT_DTYPE.fields[n][0] for n in names],
                          "offsets": [UNCERTAINTY_POINT_DTYPE.fields[n][1] for n in names], "itemsize": 56})
        pts = np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width)
        floats = [n for n in UNCERTAINTY_POINT_DTYPE.names if n not in ("person", "joint")]
        assert all(np.isfinite(pts[n]).all() for n in floats)
        assert (pts["sigma_m"] > 0.001).all() and (pts["sigma_m"] < 2.0).all()  # every joint's, mm .. m
        (sk,) = pointcloud2_to_skeleton_frame(msg).skeletons
        cov = sk.covariance_world_m2
        assert cov is not None and np.isfinite(cov[sk.valid]).all()
        np.testing.assert_allclose(np.sqrt(np.linalg.eigvalsh(cov[sk.valid]).max(axis=-1)),
                                   pts["sigma_m"], rtol=1e-4)
    last = markers[-1]
    spheres = [m for m in last.markers if m.type == SPHERE]
    assert len(spheres) == 17 and all(m.ns.endswith("joint_sigma") for m in spheres)
    assert all(m.scale.x >= 0.06 and np.isfinite(m.scale.x) for m in spheres)
