"""Fuzzing: malformed messages and records give an AdapterError or a clean result, never another exception."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from adapter_helpers import Msg, cloud, header
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from msg_adapters import (
    AdapterError,
    RosbagsTypes,
    hri_skeleton2d_to_detections2d,
    keypoints_cloud_to_detections2d,
    make_typestore,
    pointcloud2_to_skeleton_frame,
    skeleton_frame_to_markers,
    skeleton_frame_to_pointcloud2,
    skeleton_frame_to_yolo3d,
    yolo_to_detections2d,
)
from msg_adapters.layout import POINT_FIELDS
from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Detections2D, Skeleton3D, SkeletonFrame

FUZZ = settings(
    max_examples=int(os.environ.get("RUMPL_FUZZ_EXAMPLES", "120")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
FACTORY = RosbagsTypes(make_typestore())

junk = st.one_of(st.none(), st.text(max_size=3), st.lists(st.integers(), max_size=2), st.booleans())
floats = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e4, 1e4)
ints = st.integers(-(2**40), 2**40) | st.integers(-3, 20)


def _maybe(strategy: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.one_of(strategy, strategy, strategy, junk)


def _msg(required: dict[str, Any], optional: dict[str, Any] | None = None) -> st.SearchStrategy[Msg]:
    return st.fixed_dictionaries(required, optional=optional or {}).map(lambda d: Msg(**d))


headers = st.one_of(
    st.just(header()),
    _msg({"stamp": _msg({"sec": _maybe(ints), "nanosec": _maybe(ints)}), "frame_id": _maybe(st.text(max_size=5))}),
    junk,
)


def _check_detections(result: Detections2D) -> None:
    assert isinstance(result, Detections2D)
    valid = result.confidence > 0
    assert np.all(np.isfinite(result.pixels[valid])) and np.all(np.isnan(result.pixels[~valid]))
    assert np.all((result.confidence >= 0) & (result.confidence <= 1))
    assert np.all(valid.any(axis=1))  # people without a valid keypoint are left out
    assert len(result.track_ids) == result.num_persons


def _call(fn: Any, *args: Any, **kwargs: Any) -> Any:
    try:
        return fn(*args, **kwargs)
    except AdapterError as exc:
        assert str(exc)  # a message, always
        return None


# --------------------------------------------------------------------------- inputs

keypoints = _msg(
    {
        "id": _maybe(st.integers(-3, 20)),
        "point": _maybe(_msg({"x": _maybe(floats), "y": _maybe(floats)})),
        "score": floats,
    }
)
detections = _msg(
    {
        "class_id": _maybe(st.integers(-2, 3)),
        "class_name": st.sampled_from(["person", "", "car", "Person "]) | junk,
        "id": _maybe(st.text(max_size=4)),
        "keypoints": _maybe(_msg({"data": st.lists(keypoints, max_size=20)})),
    }
)
yolo_arrays = _msg({"header": headers}, {"detections": st.lists(detections, max_size=4) | junk})
# Well-formed structure, wild values: ids out of range or repeated, NaN / inf / negative scores.
clean_keypoints = _msg({"id": st.integers(0, 18), "point": _msg({"x": floats, "y": floats}), "score": floats})
clean_detections = _msg(
    {
        "class_id": st.just(0),
        "class_name": st.just("person"),
        "id": st.text(max_size=3),
        "keypoints": _msg({"data": st.lists(clean_keypoints, max_size=NUM_JOINTS, unique_by=lambda k: k.id)}),
    }
)
clean_yolo_arrays = _msg({"header": st.just(header()), "detections": st.lists(clean_detections, max_size=5)})
image_sizes = st.one_of(st.none(), st.tuples(floats, floats), st.just((640, 480)), junk)


@FUZZ
@given(msg=yolo_arrays | clean_yolo_arrays | clean_yolo_arrays, image_size=image_sizes, drop=st.booleans())
def test_fuzz_yolo(msg: Msg, image_size: Any, drop: bool) -> None:
    result = _call(yolo_to_detections2d, msg, image_size=image_size, drop_outside=drop)
    if result is not None:
        _check_detections(result)


points2d = _msg({"x": _maybe(floats), "y": _maybe(floats), "c": _maybe(floats)})
skeletons2d = _msg({"header": headers, "skeleton": st.lists(points2d, min_size=16, max_size=19) | junk})
clean_points2d = _msg({"x": floats | st.floats(-0.5, 1.5), "y": floats | st.floats(-0.5, 1.5), "c": floats})
clean_skeletons2d = _msg({"header": st.just(header()), "skeleton": st.lists(clean_points2d, min_size=18, max_size=18)})


@FUZZ
@given(
    msg=skeletons2d | clean_skeletons2d | clean_skeletons2d,
    image_size=image_sizes | st.just((640, 480)),
    drop=st.booleans(),
    track_id=_maybe(st.text(max_size=3)),
)
def test_fuzz_hri(msg: Msg, image_size: Any, drop: bool, track_id: Any) -> None:
    result = _call(hri_skeleton2d_to_detections2d, msg, image_size=image_size, drop_outside=drop, track_id=track_id)
    if result is not None:
        _check_detections(result)
        assert result.num_persons <= 1


field_names = st.sampled_from([name for name, _, _ in POINT_FIELDS] + ["rgb", ""])
point_fields = _msg(
    {
        "name": _maybe(field_names),
        "offset": _maybe(st.integers(-1, 40)),
        "datatype": _maybe(st.integers(0, 9)),
        "count": _maybe(st.integers(0, 2)),
    }
)
raw_clouds = _msg(
    {
        "header": headers,
        "height": _maybe(st.integers(0, 3) | st.integers(0, 2**33)),
        "width": _maybe(st.integers(0, 8) | st.integers(0, 2**33)),
        "fields": st.lists(point_fields, max_size=8) | st.just(cloud([]).fields) | junk,
        "is_bigendian": _maybe(st.booleans()),
        "point_step": _maybe(st.integers(0, 48)),
        "row_step": _maybe(st.integers(0, 200)),
        "data": st.binary(max_size=200) | st.lists(st.integers(-1, 256), max_size=50) | junk,
        "is_dense": st.booleans(),
    }
)
rows = st.tuples(
    floats, floats, floats, floats, st.integers(-(2**31), 2**31 - 1) | st.integers(-3, 3), st.integers(-2, 18)
)


@FUZZ
@given(msg=raw_clouds | st.lists(rows, max_size=40).map(cloud), image_size=image_sizes, drop=st.booleans())
def test_fuzz_keypoints_cloud(msg: Msg, image_size: Any, drop: bool) -> None:
    result = _call(keypoints_cloud_to_detections2d, msg, image_size=image_size, drop_outside=drop)
    if result is not None:
        _check_detections(result)
    frame = _call(pointcloud2_to_skeleton_frame, msg)
    if frame is not None:
        for s in frame.skeletons:
            assert np.all(np.isfinite(s.joints_world_m[s.valid])) and np.all(np.isnan(s.joints_world_m[~s.valid]))


def test_huge_and_empty_messages() -> None:
    empty = Msg(header=header(), detections=[])
    assert yolo_to_detections2d(empty).num_persons == 0
    huge = Msg(header=header(), detections=[Msg()] * 10_001)
    assert _call(yolo_to_detections2d, huge) is None
    too_many_points = cloud([])
    too_many_points.width, too_many_points.row_step = 2**32 - 1, 0
    assert _call(keypoints_cloud_to_detections2d, too_many_points) is None
    assert keypoints_cloud_to_detections2d(cloud([])).num_persons == 0


# --------------------------------------------------------------------------- outputs

joint_arrays = hnp.arrays(
    np.float64,
    st.sampled_from([(NUM_JOINTS, 3), (NUM_JOINTS, 3), (16, 3), (NUM_JOINTS, 2)]),
    elements=floats | st.floats(-1e39, 1e39),
)
skeletons3d = st.builds(
    Skeleton3D,
    joints_world_m=joint_arrays,
    confidence=hnp.arrays(np.float64, st.sampled_from([(NUM_JOINTS,), (NUM_JOINTS,), (3,)]), elements=floats),
    valid=hnp.arrays(np.bool_, st.sampled_from([(NUM_JOINTS,), (NUM_JOINTS,), (18,)])),
    person_id=st.integers(-5, 6) | st.integers(-(2**40), 2**40) | st.floats(0, 3),
)
frames = st.builds(
    SkeletonFrame,
    stamp_ns=st.integers(0, 2**62) | st.integers(-(2**63), 2**63),
    frame_id=st.text(max_size=5),
    skeletons=st.lists(skeletons3d, max_size=4).map(tuple),
)


def _float_fields(msg: Any) -> list[float]:
    out: list[float] = []
    for marker in msg.markers:
        out += [marker.scale.x, marker.scale.y, marker.scale.z, marker.color.a, marker.pose.orientation.w]
        out += [v for p in marker.points for v in (p.x, p.y, p.z)]
    return out


@FUZZ
@given(frame=frames)
def test_fuzz_outputs(frame: SkeletonFrame) -> None:
    cloud_msg = _call(skeleton_frame_to_pointcloud2, frame, FACTORY)
    if cloud_msg is not None:
        back = pointcloud2_to_skeleton_frame(cloud_msg)
        assert len(back.skeletons) <= len(frame.skeletons)
        for s in back.skeletons:
            assert np.all(np.isfinite(s.joints_world_m[s.valid]))
    markers = _call(skeleton_frame_to_markers, frame, FACTORY, delete_all=True)
    if markers is not None:
        assert np.all(np.isfinite(_float_fields(markers)))
        for m in markers.markers:
            assert m.color.a > 0 and len(m.colors) in (0, len(m.points))
            assert m.type != 5 or len(m.points) % 2 == 0
    yolo = _call(skeleton_frame_to_yolo3d, frame, FACTORY)
    if yolo is not None:
        for det in yolo.detections:
            assert all(1 <= kp.id <= NUM_JOINTS and np.isfinite(kp.point.x) for kp in det.keypoints3d.data)
