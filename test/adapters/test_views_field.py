"""The person-level ``views`` field of the 3D skeleton cloud (docs/messages.md, "The views field")."""

from __future__ import annotations

import numpy as np
import pytest

from msg_adapters import (
    AdapterError,
    RosbagsTypes,
    make_typestore,
    pointcloud2_to_skeleton_frame,
    read_skeleton_points,
    skeleton_frame_to_pointcloud2,
)
from rumpl_ros.types import Skeleton3D, SkeletonFrame


def _skeleton(pid: int, views: int, cov: bool = False) -> Skeleton3D:
    rng = np.random.default_rng(pid)
    valid = np.ones(17, bool)
    valid[3] = False
    covariance = np.tile(np.eye(3) * 0.01, (17, 1, 1)) if cov else None
    return Skeleton3D(rng.normal(size=(17, 3)), np.full(17, 0.5), valid, pid, views=views,
                      covariance_world_m2=covariance)


@pytest.mark.parametrize("with_cov", [False, True])
def test_views_round_trip_and_layout(with_cov: bool) -> None:
    factory = RosbagsTypes(make_typestore())
    frame = SkeletonFrame(5, "world", (_skeleton(0, 1, with_cov), _skeleton(1, 3, with_cov)))
    msg = skeleton_frame_to_pointcloud2(frame, factory)
    names = [f.name for f in msg.fields]
    assert names[-1] == "views" and msg.point_step == (56 if with_cov else 28)
    assert {f.name: f.offset for f in msg.fields}["views"] == msg.point_step - 4
    points = read_skeleton_points(msg)
    assert points.views is not None and sorted(set(points.views.tolist())) == [1, 3]
    assert (points.views[points.person == 0] == 1).all()
    back = pointcloud2_to_skeleton_frame(msg)
    assert [s.views for s in back.skeletons] == [1, 3]
    np.testing.assert_allclose(back.skeletons[0].joints_world_m[frame.skeletons[0].valid],
                               frame.skeletons[0].joints_world_m[frame.skeletons[0].valid], atol=1e-6)


def test_no_views_field_when_unknown() -> None:
    msg = skeleton_frame_to_pointcloud2(SkeletonFrame(5, "world", (_skeleton(0, 0),)), RosbagsTypes(make_typestore()))
    assert "views" not in [f.name for f in msg.fields] and msg.point_step == 24
    assert read_skeleton_points(msg).views is None
    assert pointcloud2_to_skeleton_frame(msg).skeletons[0].views == 0


def test_negative_views_is_an_error() -> None:
    with pytest.raises(AdapterError, match="views"):
        skeleton_frame_to_pointcloud2(SkeletonFrame(5, "world", (_skeleton(0, -1),)), RosbagsTypes(make_typestore()))
