"""Reading skeleton clouds written by others: padding, extra fields, big-endian, several rows; errors."""

from __future__ import annotations

import numpy as np
import pytest
from adapter_helpers import Msg, cloud, header

from msg_adapters import AdapterError, read_skeleton_points

ROWS = [(1.0, 2.0, 3.0, 0.5, 7, 0), (4.0, 5.0, 6.0, 0.25, 7, 16), (7.0, 8.0, 9.0, 1.0, -1, 4)]


def _foreign(big_endian: bool, height: int) -> Msg:
    """Fields in another order, float64 coordinates, uint8 joint, an extra field, 40-byte points, row padding."""
    order = ">" if big_endian else "<"
    dtype = np.dtype(
        {
            "names": ["joint", "rgb", "x", "y", "z", "confidence", "person"],
            "formats": ["u1", order + "u4", order + "f8", order + "f8", order + "f8", order + "f4", order + "i2"],
            "offsets": [0, 4, 8, 16, 24, 32, 36],
            "itemsize": 40,
        }
    )
    points = np.zeros(len(ROWS) + 1, dtype=dtype)  # one padding point so rows split evenly
    for i, (x, y, z, c, p, j) in enumerate(ROWS):
        points[i] = (j, 0xFFFFFF, x, y, z, c, p)
    points[-1] = (5, 0, 0.0, 0.0, 0.0, 0.0, 99)
    width = len(points) // height
    rows = points.reshape(height, width)
    data = b"".join(r.tobytes() + b"\0" * 8 for r in rows)  # 8 bytes of row padding
    fields = [(n, dtype.fields[n][1], code) for n, code in zip(dtype.names, (2, 6, 8, 8, 8, 7, 3), strict=True)]
    return Msg(
        header=header(frame_id="cam"),
        height=height,
        width=width,
        fields=[Msg(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=big_endian,
        point_step=40,
        row_step=40 * width + 8,
        data=data,
        is_dense=True,
    )


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("height", [1, 2])
def test_reads_foreign_layouts(big_endian: bool, height: int) -> None:
    points = read_skeleton_points(_foreign(big_endian, height))
    assert points.joint.tolist() == [0, 16, 4, 5]
    assert points.person.tolist() == [7, 7, -1, 99]
    np.testing.assert_allclose(points.xyz[:3], [r[:3] for r in ROWS])
    np.testing.assert_allclose(points.confidence[:3], [0.5, 0.25, 1.0])
    assert points.frame_id == "cam"


@pytest.mark.parametrize("data", [list(cloud(ROWS).data), np.frombuffer(cloud(ROWS).data, np.uint8), bytearray(72)])
def test_buffer_types(data: object) -> None:
    msg = cloud(ROWS)
    msg.data = data
    assert read_skeleton_points(msg).joint.shape == (3,)


def _broken(**changes: object) -> Msg:
    msg = cloud(ROWS)
    for key, value in changes.items():
        setattr(msg, key, value)
    return msg


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        (_broken(height=2), r"data has 72 bytes, expected row_step 72 \* height 2"),
        (_broken(width=4, row_step=96), r"data has 72 bytes, expected row_step 96"),
        (_broken(row_step=10), r"row_step 10 < width 3 \* point_step 24"),
        (_broken(point_step=16, row_step=48), r"field 'person' \(offset 16\) does not fit point_step 16"),
        (_broken(fields=[]), r"not a skeleton cloud: no field 'x' \(fields: none\)"),
        (_broken(height=2**20, width=2**20), "more than the"),
        (_broken(data="abc"), "expected a uint8 buffer"),
        (_broken(data=[1, 2, 300]), r"outside 0\.\.255"),
        (_broken(is_bigendian="yes"), "expected a bool"),
        (_broken(width=-1), r"-1 is outside"),
        (_broken(header=None), r"PointCloud2\.header: no field 'stamp'"),
    ],
)
def test_structural_errors(msg: Msg, match: str) -> None:
    with pytest.raises(AdapterError, match=match):
        read_skeleton_points(msg)


def test_field_type_and_joint_errors() -> None:
    msg = cloud(ROWS)
    msg.fields[5].datatype = 7
    with pytest.raises(AdapterError, match="field 'joint' has PointField datatype 7"):
        read_skeleton_points(msg)
    msg = cloud(ROWS)
    msg.fields[0].count = 3
    with pytest.raises(AdapterError, match="field 'x' has count 3"):
        read_skeleton_points(msg)
    with pytest.raises(AdapterError, match=r"joint index 17 at point 1 is outside 0\.\.16"):
        read_skeleton_points(cloud([ROWS[0], (0.0, 0.0, 0.0, 1.0, 0, 17)]))
    msg = cloud(ROWS)
    msg.fields.append(Msg(name="x", offset=0, datatype=7, count=1))
    with pytest.raises(AdapterError, match="field 'x' appears twice"):
        read_skeleton_points(msg)
