"""People that one camera sees: association by rays, depth from the track or a body-size prior, ids kept.

Unit tests of ``pipeline.single_view`` and the tracker's ``assigned`` matching, then the whole
``LiftingPipeline`` with the shipped model on two cameras, one of which loses the person for two
seconds (the frames are built from a known motion projected through a distorted rig).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.pipeline.errors import PipelineError
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig
from rumpl_ros.pipeline.multi_association import view_rays
from rumpl_ros.pipeline.single_view import (
    BONE_LENGTHS_M,
    SingleViewConfig,
    bone_lengths,
    place_with_prior,
    place_with_track,
    range_from_bones,
    ray_point_distances,
    ray_track_distances,
)
from rumpl_ros.pipeline.tracking import Tracker, TrackerConfig
from rumpl_ros.types import Detections2D, Skeleton3D

#: A standing 1.75 m adult, COCO-17, metres (x forward, y left, z up), facing +x.
STANDING_M = np.array([
    [0.10, 0.00, 1.62], [0.08, 0.03, 1.66], [0.08, -0.03, 1.66], [0.02, 0.07, 1.64], [0.02, -0.07, 1.64],
    [0.00, 0.19, 1.42], [0.00, -0.19, 1.42], [0.02, 0.24, 1.14], [0.02, -0.24, 1.14], [0.08, 0.25, 0.88],
    [0.08, -0.25, 0.88], [0.00, 0.11, 0.95], [0.00, -0.11, 0.95], [0.03, 0.12, 0.52], [0.03, -0.12, 0.52],
    [0.00, 0.12, 0.09], [0.00, -0.12, 0.09],
])
FPS = 30.0


def _camera(name: str, eye: tuple[float, float, float], target: tuple[float, float, float] = (0.0, 0.0, 1.0),
            f: float = 1000.0) -> Camera:
    eye_m = np.asarray(eye, dtype=float)
    R = look_at_rotation(eye_m, np.asarray(target, dtype=float))
    K = np.array([[f, 0, 640], [0, f, 360], [0, 0, 1.0]])
    return Camera(name, K, np.array([-0.1, 0.03, 0.0005, -0.0005, 0.0]), (1280, 720), R=R, t=-R @ eye_m,
                  frame_id=f"{name}_optical_frame")


def _rays(cam: Camera, joints_m: np.ndarray, noise_px: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    px = project_points_world(cam, joints_m)[0] + np.random.default_rng(seed).normal(0, noise_px, (17, 2))
    det = Detections2D(0, cam.frame_id, px[None], np.full((1, 17), 0.9))
    return view_rays(cam, det).dirs_world[0], det.confidence[0]


def _depth_in(cam: Camera, points_m: np.ndarray) -> np.ndarray:
    """Optical-axis depth of points in ``cam``, metres."""
    return (points_m @ cam.R.T + cam.t)[..., 2]


def test_config_rejects_bad_values() -> None:
    with pytest.raises(PipelineError, match="min_keypoints"):
        SingleViewConfig(min_keypoints=0)
    with pytest.raises(PipelineError, match="min_range_m"):
        SingleViewConfig(min_range_m=2.0, max_range_m=1.0)


def test_ray_point_distance_is_to_the_half_line() -> None:
    c, d = np.zeros(3), np.array([1.0, 0.0, 0.0])
    assert ray_point_distances(c, d, np.array([3.0, 0.4, 0.0])) == pytest.approx(0.4)
    assert ray_point_distances(c, d, np.array([-2.0, 0.0, 0.0])) == pytest.approx(2.0)  # behind: to the origin


def test_ray_track_distance_prefers_the_track_on_the_rays() -> None:
    cam = _camera("c", (5.0, 0.0, 1.6))
    person = STANDING_M
    dirs, conf = _rays(cam, person, noise_px=1.0)
    near = person + np.array([0.0, 0.05, 0.0])
    far = person + np.array([0.0, 0.6, 0.0])
    along = person + 0.8 * (person.mean(axis=0) - cam.centre_world) / np.linalg.norm(person.mean(0) - cam.centre_world)
    cost = ray_track_distances(cam.centre_world, dirs[None], conf[None], np.stack([near, far, along]))[:, 0]
    assert cost[0] < 0.08 and cost[1] > 0.5
    assert cost[2] < 0.1  # the same person further along the rays: one camera cannot tell


@pytest.mark.parametrize("distance_m", [2.5, 5.0, 8.0])
def test_prior_depth_is_in_front_and_near_the_truth(distance_m: float) -> None:
    cam = _camera("c", (distance_m, 0.0, 1.5), f=900.0)
    dirs, conf = _rays(cam, STANDING_M, noise_px=1.0)
    joints = place_with_prior(cam.centre_world, dirs, conf, SingleViewConfig())
    assert joints is not None and np.isfinite(joints).all()
    assert (_depth_in(cam, joints) > 0.25).all()
    true_range = np.linalg.norm(STANDING_M - cam.centre_world, axis=-1)
    placed = np.linalg.norm(joints - cam.centre_world, axis=-1)
    assert abs(np.median(placed) / np.median(true_range) - 1.0) < 0.15
    # on the detection's rays: the skeleton reprojects onto the keypoints
    np.testing.assert_allclose((joints - cam.centre_world) / placed[:, None], dirs, atol=1e-9)


def test_prior_needs_three_bones_and_leaves_unseen_joints_out() -> None:
    cam = _camera("c", (4.0, 0.0, 1.5))
    dirs, conf = _rays(cam, STANDING_M)
    few = np.zeros(17)
    few[[5, 7, 9]] = 0.9  # two bones
    assert place_with_prior(cam.centre_world, dirs, few, SingleViewConfig()) is None
    some = conf.copy()
    some[[0, 1, 2, 3, 4]] = 0.0
    joints = place_with_prior(cam.centre_world, dirs, some, SingleViewConfig())
    assert joints is not None and np.isnan(joints[:5]).all() and np.isfinite(joints[5:]).all()


def test_track_depth_keeps_the_tracks_range_and_the_detections_rays() -> None:
    cam = _camera("c", (5.0, 0.0, 1.6))
    moved = STANDING_M + np.array([0.0, 0.3, 0.0])  # the person stepped sideways since the prediction
    dirs, conf = _rays(cam, moved, noise_px=0.5)
    joints = place_with_track(cam.centre_world, dirs, conf, STANDING_M, SingleViewConfig())
    assert joints is not None and np.isfinite(joints).all()
    assert np.linalg.norm(joints - moved, axis=-1).mean() < 0.08
    # given a person range, the joints keep their relative ranges around it
    shifted = place_with_track(cam.centre_world, dirs, conf, STANDING_M, SingleViewConfig(), person_range_m=6.0)
    assert shifted is not None
    r = np.linalg.norm(shifted - cam.centre_world, axis=-1)
    assert 5.6 < np.median(r) < 6.4


def test_track_behind_the_camera_still_gives_a_skeleton_in_front() -> None:
    cam = _camera("c", (5.0, 0.0, 1.6))
    dirs, conf = _rays(cam, STANDING_M)
    behind = 2 * cam.centre_world - STANDING_M  # the prediction mirrored behind the camera
    for person_range in (None, -3.0):
        joints = place_with_track(cam.centre_world, dirs, conf, behind, SingleViewConfig(), person_range)
        assert joints is not None and np.isfinite(joints).all()
        assert (_depth_in(cam, joints) > 0.0).all()
        assert (np.linalg.norm(joints - cam.centre_world, axis=-1) >= SingleViewConfig().min_range_m - 1e-9).all()


def test_bones_give_the_range_of_a_person_of_known_size() -> None:
    cam = _camera("c", (6.0, 0.0, 1.5), f=1400.0)
    dirs, conf = _rays(cam, STANDING_M, noise_px=0.5)
    r = range_from_bones(dirs, conf > 0, bone_lengths(STANDING_M))
    true = np.linalg.norm(STANDING_M - cam.centre_world, axis=-1)
    assert r is not None and abs(r / np.median(true) - 1.0) < 0.1
    assert range_from_bones(dirs, np.zeros(17, bool), BONE_LENGTHS_M) is None


def test_tracker_assigned_skeleton_keeps_its_id_beyond_the_gate() -> None:
    sk = Skeleton3D(STANDING_M, np.ones(17), np.ones(17, bool))
    far = Skeleton3D(STANDING_M + np.array([2.0, 0.0, 0.0]), np.ones(17), np.ones(17, bool))
    plain = Tracker(TrackerConfig(min_hits=1))
    (first,) = plain.update(0, [sk])
    (moved,) = plain.update(33_000_000, [far])
    assert moved.person_id != first.person_id  # 2 m away: a new track without an assignment
    tracker = Tracker(TrackerConfig(min_hits=1))
    (first,) = tracker.update(0, [sk])
    (kept,) = tracker.update(33_000_000, [far], {0: first.person_id})
    assert kept.person_id == first.person_id
    ((pid, pred, coast_s, velocity),) = tracker.predicted(66_000_000)
    assert pid == first.person_id and coast_s == pytest.approx(0.033) and np.isfinite(pred).all()
    assert velocity.shape == (3,)
    (again,) = tracker.update(99_000_000, [far], {0: 12345})  # an id that is not alive: matched as usual
    assert again.person_id == first.person_id


# --------------------------------------------------------------------------- the whole pipeline


def _walk(frames: int) -> np.ndarray:
    """(F, 17, 3) the standing adult walking along +y at 0.6 m/s, facing +x, arms swinging."""
    t = np.arange(frames) / FPS
    out = np.repeat(STANDING_M[None], frames, axis=0).copy()
    swing = 0.2 * np.sin(2 * np.pi * 0.9 * t)
    out[:, [9, 10], 0] += np.stack([swing, -swing], axis=1)
    out[:, :, 1] += (0.6 * t - 0.6 * t[-1] / 2)[:, None]
    return out


def _rig() -> list[Camera]:
    return [_camera("cam0", (4.5, -1.0, 2.2), f=1000.0), _camera("cam1", (0.5, -4.5, 2.6), f=1100.0)]


def _views(cams: list[Camera], joints_m: np.ndarray, frame: int, hidden: set[str], rng: np.random.Generator
           ) -> dict[str, Detections2D]:
    stamp = round(frame * 1e9 / FPS)
    out = {}
    for cam in cams:
        if cam.name in hidden:
            out[cam.name] = Detections2D.empty(stamp, cam.frame_id, cam.name)
            continue
        px = project_points_world(cam, joints_m)[0] + rng.normal(0, 1.5, (17, 2))
        out[cam.name] = Detections2D(stamp, cam.frame_id, px[None], np.full((1, 17), 0.85), ("",), cam.name)
    return out


@pytest.fixture(scope="module")
def lifter(lifter_model_path: Path) -> Lifter:
    return Lifter(lifter_model_path, threads=1)


@pytest.mark.parametrize("multi_person", [True, False])
def test_a_person_leaving_one_cameras_view_for_two_seconds_keeps_its_id(lifter: Lifter, multi_person: bool) -> None:
    frames, gone = 150, range(45, 105)  # cam1 loses the person for 60 frames (2 s)
    cams, motion = _rig(), _walk(150)
    pipe = LiftingPipeline(lifter, {c.name: c for c in cams},
                           PipelineConfig(multi_person=multi_person, tracking=TrackerConfig(),
                                          single_view=SingleViewConfig(), world_up=(0.0, 0.0, 1.0)))
    rng = np.random.default_rng(3)
    out = []
    for f in range(frames):
        frame = pipe.process(round(f * 1e9 / FPS), _views(cams, motion[f], f, {"cam1"} if f in gone else set(), rng))
        assert len(frame.skeletons) == 1, f"frame {f}: {len(frame.skeletons)} skeletons"
        out.append(frame.skeletons[0])
    ids = {s.person_id for s in out[TrackerConfig().min_hits:]}
    assert len(ids) == 1 and min(ids) >= 0, f"track ids {ids}"
    assert all(s.views == 1 for f, s in enumerate(out) if f in gone)
    assert all(s.views == 2 for f, s in enumerate(out) if f not in gone)
    assert pipe.counters["single_view_with_track"] == len(gone)
    for f in gone:
        s = out[f]
        joints = s.joints_world_m[s.valid]
        assert s.valid.sum() >= 15 and np.isfinite(joints).all()
        assert (_depth_in(cams[0], joints) > 0.3).all()
        assert (s.confidence[s.valid] <= 0.3 * 0.85 + 1e-9).all()
        assert s.joint_views is not None and (s.joint_views[s.valid] == 1).all()
        err = np.linalg.norm(joints - motion[f][s.valid], axis=-1).mean()
        assert err < 0.45, f"frame {f}: mean joint error {err:.2f} m"
        if lifter.has_uncertainty:  # the depth of one view is uncertain: a large variance along the rays
            cov = s.covariance_world_m2
            assert cov is not None and np.isfinite(cov[s.valid]).all()
            ray = (joints - cams[0].centre_world) / np.linalg.norm(joints - cams[0].centre_world, axis=-1)[:, None]
            along = np.einsum("ji,jik,jk->j", ray, cov[s.valid], ray)
            assert (np.linalg.eigvalsh(cov[s.valid]).min(axis=-1) > -1e-9).all() and (along > 0.05 ** 2).all()
    if lifter.has_uncertainty:
        two_view = out[20].covariance_world_m2
        assert two_view is not None
        seen = out[20].valid
        assert np.median(np.trace(two_view[seen], axis1=-2, axis2=-1)) < np.median(
            np.trace(out[60].covariance_world_m2[out[60].valid], axis1=-2, axis2=-1))
    two = [np.linalg.norm(out[f].joints_world_m - motion[f], axis=-1).mean() for f in range(10, 45)]
    assert np.mean(two) < 0.1


def test_a_person_only_one_camera_ever_sees_is_lifted_from_the_size_prior(lifter: Lifter) -> None:
    cams, motion = _rig(), _walk(40)
    pipe = LiftingPipeline(lifter, {c.name: c for c in cams},
                           PipelineConfig(multi_person=True, tracking=TrackerConfig(), single_view=SingleViewConfig()))
    rng = np.random.default_rng(0)
    frames = [pipe.process(round(f * 1e9 / FPS), _views(cams, motion[f], f, {"cam1"}, rng)) for f in range(40)]
    assert all(len(fr.skeletons) == 1 and fr.skeletons[0].views == 1 for fr in frames)
    assert len({fr.skeletons[0].person_id for fr in frames[3:]}) == 1 and frames[-1].skeletons[0].person_id >= 0
    for f, fr in enumerate(frames):
        s = fr.skeletons[0]
        pts = s.joints_world_m[s.valid]
        assert np.isfinite(pts).all() and (_depth_in(cams[0], pts) > 0).all()
        true_range = np.median(np.linalg.norm(motion[f] - cams[0].centre_world, axis=-1))
        placed = np.median(np.linalg.norm(s.joints_world_m[s.valid] - cams[0].centre_world, axis=-1))
        assert abs(placed / true_range - 1.0) < 0.2
    assert pipe.counters["single_view_without_track"] >= 1


def test_single_view_off_drops_one_camera_people(lifter: Lifter) -> None:
    cams, motion = _rig(), _walk(5)
    pipe = LiftingPipeline(lifter, {c.name: c for c in cams}, PipelineConfig(multi_person=True,
                                                                             tracking=TrackerConfig()))
    rng = np.random.default_rng(0)
    assert all(not pipe.process(f, _views(cams, motion[f], f, {"cam1"}, rng)).skeletons for f in range(5))


def test_garbage_single_view_detections_never_give_nan_or_points_behind_the_camera(lifter: Lifter) -> None:
    cams = _rig()
    pipe = LiftingPipeline(lifter, {c.name: c for c in cams},
                           PipelineConfig(multi_person=True, tracking=TrackerConfig(min_hits=1),
                                          single_view=SingleViewConfig(min_keypoints=3)))
    rng = np.random.default_rng(7)
    for f in range(60):
        px = rng.uniform(-40, 1320, (3, 17, 2))
        px[:, :, 1] = rng.uniform(-40, 760, (3, 17))
        conf = np.where(rng.random((3, 17)) < 0.6, rng.uniform(0.05, 1.0, (3, 17)), 0.0)
        if f % 7 == 0:
            px[0, :, :] = px[0, 0]  # every keypoint on one pixel: no bone has a size
        views = {"cam0": Detections2D(f, "cam0_optical_frame", px, conf, camera="cam0"),
                 "cam1": Detections2D.empty(f, "cam1_optical_frame", "cam1")}
        frame = pipe.process(round(f * 1e9 / FPS), views)
        for s in frame.skeletons:
            pts = s.joints_world_m[s.valid]
            assert np.isfinite(pts).all() and np.isfinite(s.confidence).all()
            assert (_depth_in(cams[0], pts) > 0).all()


def test_one_camera_sets_are_lifted_with_sync_min_views_one(lifter: Lifter) -> None:
    """Only cam0 publishes: with ``min_views`` 1 the synchroniser emits one-camera sets at the deadline and
    the single-view path lifts them (never as a one-view person given to the multi-view lift)."""
    from msg_adapters import RosbagsTypes, detections2d_to_keypoints_cloud, make_typestore
    from rumpl_ros.pipeline.session import CameraSource, LiftingSession, SessionConfig

    cams, motion = _rig(), _walk(30)
    factory = RosbagsTypes(make_typestore())
    session = LiftingSession(
        [CameraSource(c.name, "keypoints_cloud", c) for c in cams], lifter,
        SessionConfig(min_views=1, pipeline=PipelineConfig(min_views=1, multi_person=True, tracking=TrackerConfig(),
                                                           single_view=SingleViewConfig())))
    rng = np.random.default_rng(0)
    frames = []
    for f in range(30):
        det = _views(cams, motion[f], f, set(), rng)["cam0"]
        frames += session.on_keypoints("cam0", detections2d_to_keypoints_cloud(det, factory))
    frames += session.flush()
    assert len(frames) >= 28 and all(fr.cameras == ("cam0",) for fr in frames)
    assert all(len(fr.skeletons) == 1 and fr.skeletons[0].views == 1 for fr in frames)
    assert session.pipeline.counters["persons_below_min_views"] == 0
