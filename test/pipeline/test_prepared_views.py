"""Per-camera work at a message's arrival (``LiftingPipeline.prepare``): the same skeletons and counts as
preparing every view when its set completes, and a calibration change in between is followed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msg_adapters import RosbagsTypes, detections2d_to_keypoints_cloud, get_input_adapter, make_typestore
from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene
from rumpl_ros.geometry import Camera, rotation_to_quaternion_xyzw
from rumpl_ros.geometry.projection import CameraBatch
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig, PreparedView
from rumpl_ros.pipeline.multi_association import view_rays_many
from rumpl_ros.pipeline.session import CameraSource, LiftingSession, SessionConfig
from rumpl_ros.pipeline.single_view import SingleViewConfig
from rumpl_ros.pipeline.tracking import TrackerConfig
from rumpl_ros.types import Detections2D, SkeletonFrame

PERIOD_NS = 33_333_333


@pytest.fixture(scope="module")
def lifter(lifter_model_path: Path) -> Lifter:
    return Lifter(lifter_model_path)


@pytest.fixture(scope="module")
def scene():  # 4 cameras x 3 walking people, 40 frames
    return synthesize_scene(SyntheticBagConfig(frames=40, cameras=4, people=3, seed=3))


FACTORY = RosbagsTypes(make_typestore())


def _frame_messages(scene, f: int) -> dict[str, object]:
    """Frame ``f``'s keypoint clouds, by camera."""
    stamp = 1_000_000_000 + f * PERIOD_NS
    return {c.name: detections2d_to_keypoints_cloud(Detections2D(
        stamp, c.frame_id, scene.people_pixels[f, v], scene.people_confidence[f, v]), FACTORY)
        for v, c in enumerate(scene.cameras)}


def _frame_views(scene, f: int) -> dict[str, Detections2D]:
    """Frame ``f``'s detections as the session converts its messages."""
    adapter = get_input_adapter("keypoints_cloud")
    return {name: adapter.convert(msg, camera=name, image_size=None, track_id="")
            for name, msg in _frame_messages(scene, f).items()}


def _session(cameras: list[Camera], lifter: Lifter, pipeline: PipelineConfig) -> LiftingSession:
    return LiftingSession([CameraSource(c.name, "keypoints_cloud", c) for c in cameras], lifter,
                          SessionConfig(pipeline=pipeline))


def _same_frames(a: list[SkeletonFrame], b: list[SkeletonFrame]) -> None:
    assert [f.stamp_ns for f in a] == [f.stamp_ns for f in b]
    for fa, fb in zip(a, b, strict=True):
        assert fa.cameras == fb.cameras and len(fa.skeletons) == len(fb.skeletons)
        for sa, sb in zip(fa.skeletons, fb.skeletons, strict=True):
            assert sa.person_id == sb.person_id and sa.views == sb.views
            np.testing.assert_array_equal(sa.valid, sb.valid)
            np.testing.assert_array_equal(sa.joints_world_m, sb.joints_world_m)
            np.testing.assert_array_equal(sa.confidence, sb.confidence)


def test_views_prepared_at_arrival_give_the_skeletons_of_preparing_at_set_time(scene, lifter: Lifter) -> None:
    config = PipelineConfig(multi_person=True, tracking=TrackerConfig(), single_view=SingleViewConfig(),
                            world_up=(0.0, 0.0, 1.0))
    session = _session(scene.cameras, lifter, config)
    reference = LiftingPipeline(lifter, {c.name: c for c in scene.cameras}, config)  # given the raw detections
    live: list[SkeletonFrame] = []
    at_set_time: list[SkeletonFrame] = []
    for f in range(scene.people_pixels.shape[0]):
        views = _frame_views(scene, f)
        for name, msg in _frame_messages(scene, f).items():
            live += session.on_keypoints(name, msg)
        at_set_time.append(reference.process(next(iter(views.values())).stamp_ns, views))
    live += session.flush()
    assert len(live) == scene.people_pixels.shape[0] and sum(len(f.skeletons) for f in live) > 0
    _same_frames(live, at_set_time)
    assert session.pipeline.counters == reference.counters  # the cleaning counts too, once per set


def test_one_cameras_rays_are_those_of_all_cameras_undistorted_together(scene) -> None:
    views = _frame_views(scene, 0)
    together = view_rays_many(scene.cameras, [views[c.name] for c in scene.cameras])
    for cam, rays in zip(scene.cameras, together, strict=True):
        alone = view_rays_many([cam], [views[cam.name]], CameraBatch([cam]))[0]
        np.testing.assert_array_equal(alone.points_norm, rays.points_norm)
        np.testing.assert_array_equal(alone.dirs_world, rays.dirs_world)


def test_a_calibration_change_before_the_set_completes_is_lifted_with_the_new_calibration(
        scene, lifter: Lifter) -> None:
    config = PipelineConfig(multi_person=True, world_up=(0.0, 0.0, 1.0))
    first = scene.cameras[0]
    moved = first.with_pose(first.R, first.t + np.array([0.05, 0.0, 0.0]))
    views, messages = _frame_views(scene, 5), _frame_messages(scene, 5)
    session = _session(scene.cameras, lifter, config)
    assert session.on_keypoints(first.name, messages[first.name]) == []  # prepared with the old calibration
    session.set_extrinsics(first.name, moved.R, moved.t)
    frames: list[SkeletonFrame] = []
    for name, msg in list(messages.items())[1:]:
        frames += session.on_keypoints(name, msg)
    assert len(frames) == 1
    new_rig = {c.name: c for c in [moved, *scene.cameras[1:]]}
    stamp = views[first.name].stamp_ns
    _same_frames(frames, [LiftingPipeline(lifter, new_rig, config).process(stamp, views)])
    old = LiftingPipeline(lifter, {c.name: c for c in scene.cameras}, config).process(stamp, views)
    assert not np.array_equal(frames[0].skeletons[0].joints_world_m, old.skeletons[0].joints_world_m)


def test_a_view_prepared_without_calibration_is_prepared_when_the_calibration_comes(scene, lifter: Lifter) -> None:
    config = PipelineConfig(multi_person=True, world_up=(0.0, 0.0, 1.0))
    rig = {c.name: c for c in scene.cameras}
    views = _frame_views(scene, 8)
    pipe = LiftingPipeline(lifter, {n: c for n, c in rig.items() if n != scene.cameras[0].name}, config)
    prepared = {n: pipe.prepare(n, d) for n, d in views.items()}
    assert prepared[scene.cameras[0].name].camera is None and prepared[scene.cameras[0].name].usable is None
    pipe.set_camera(scene.cameras[0].name, scene.cameras[0])
    assert all(isinstance(v, PreparedView) for v in prepared.values())
    _same_frames([pipe.process(0, prepared)], [LiftingPipeline(lifter, rig, config).process(0, views)])
    assert pipe.counters["no_calibration/" + scene.cameras[0].name] == 0


def _transform_of(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion xyzw) of the camera optical frame in the world, as TF gives it."""
    return camera.centre_world, rotation_to_quaternion_xyzw(camera.R.T)


def test_the_same_transform_again_keeps_the_camera_and_the_views_prepared_with_it(scene, lifter: Lifter) -> None:
    config = PipelineConfig(multi_person=True, world_up=(0.0, 0.0, 1.0))
    session = _session(scene.cameras, lifter, config)
    first = scene.cameras[0]
    session.on_transform("world", first.frame_id, *_transform_of(first))  # the pose as TF gives it
    installed = session.pipeline.cameras[first.name]
    messages = _frame_messages(scene, 5)
    assert session.on_keypoints(first.name, messages[first.name]) == []
    session.on_transform("world", first.frame_id, *_transform_of(first))  # looked up again for the next message
    assert session.pipeline.cameras[first.name] is installed and session.cameras[first.name].camera is not None
    rebuilt: list[Detections2D] = []
    prepare = session.pipeline.prepare
    session.pipeline.prepare = lambda name, det: rebuilt.append(det) or prepare(name, det)
    frames: list[SkeletonFrame] = []
    for name, msg in list(messages.items())[1:]:
        frames += session.on_keypoints(name, msg)
    assert len(frames) == 1 and len(rebuilt) == len(messages) - 1  # the first camera's view was not prepared again
    moved = first.with_pose(first.R, first.t + np.array([0.05, 0.0, 0.0]))
    session.on_transform("world", first.frame_id, *_transform_of(moved))
    assert session.pipeline.cameras[first.name] is not installed
    np.testing.assert_allclose(session.pipeline.cameras[first.name].t, moved.t, atol=1e-12)
