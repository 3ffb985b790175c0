"""Plain ``SimpleNamespace`` messages (duck-typed stand-ins) and record builders for the tests."""

from __future__ import annotations

from types import SimpleNamespace as Msg
from typing import Any

import numpy as np

from msg_adapters.layout import POINT_DTYPE, POINT_FIELDS, POINT_STEP
from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Skeleton3D

STAMP_NS = 1_700_000_000_123_456_789


def header(stamp_ns: int = STAMP_NS, frame_id: str = "cam0_optical") -> Msg:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return Msg(stamp=Msg(sec=sec, nanosec=nanosec), frame_id=frame_id)


def yolo_keypoint(kid: int, x: float, y: float, score: float) -> Msg:
    return Msg(id=kid, point=Msg(x=x, y=y), score=score)


def yolo_detection(keypoints: list[Msg], *, det_id: str = "", class_name: str = "person", class_id: int = 0) -> Msg:
    return Msg(class_id=class_id, class_name=class_name, score=0.9, id=det_id, keypoints=Msg(data=keypoints))


def yolo_array(detections: list[Msg], **kw: Any) -> Msg:
    return Msg(header=header(**kw), detections=detections)


def hri_skeleton(points: list[tuple[float, float, float]], **kw: Any) -> Msg:
    return Msg(header=header(**kw), skeleton=[Msg(x=x, y=y, c=c) for x, y, c in points])


def cloud(rows: list[tuple[float, float, float, float, int, int]], frame_id: str = "cam0_optical") -> Msg:
    """A skeleton-layout PointCloud2 stand-in from ``(x, y, z, confidence, person, joint)`` rows."""
    points = np.zeros(len(rows), dtype=POINT_DTYPE)
    with np.errstate(over="ignore"):  # fuzzed rows may overflow float32: that is the point
        for i, row in enumerate(rows):
            points[i] = row
    return Msg(
        header=header(frame_id=frame_id),
        height=1,
        width=len(rows),
        fields=[Msg(name=n, offset=o, datatype=d, count=1) for n, o, d in POINT_FIELDS],
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * len(rows),
        data=points.tobytes(),
        is_dense=True,
    )


def skeleton(seed: int, person_id: int = -1, invalid: tuple[int, ...] = ()) -> Skeleton3D:
    rng = np.random.default_rng(seed)
    joints = rng.uniform(-2.0, 2.0, (NUM_JOINTS, 3))
    valid = np.ones(NUM_JOINTS, dtype=bool)
    valid[list(invalid)] = False
    joints[~valid] = np.nan
    conf = np.where(valid, rng.uniform(0.1, 1.0, NUM_JOINTS), 0.0)
    return Skeleton3D(joints, conf, valid, person_id)
