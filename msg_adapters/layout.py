"""The structured skeleton layout: keypoints as a ``sensor_msgs/PointCloud2`` (one point per joint).

Used for the 3D output (world metres) and for the node's own 2D input format
(pixels: ``x = u``, ``y = v``, ``z = 0``). See ``docs/messages.md``.

========== ======= ====== ===========================================================
field      type    offset meaning
========== ======= ====== ===========================================================
x          float32 0      world x, metres (3D) / pixel u (2D)
y          float32 4      world y, metres (3D) / pixel v (2D)
z          float32 8      world z, metres (3D) / 0 (2D)
confidence float32 12     joint confidence in [0, 1]
person     int32   16     track id (>= 0); negative: untracked, each value a distinct person
joint      int32   20     COCO-17 joint index, 0..16
========== ======= ====== ===========================================================

``height = 1``, ``width`` = number of points, ``point_step = 24``,
``row_step = 24 * width``, little-endian, ``is_dense = True``. Only valid joints
are written, so no value is ever NaN. Writers put each person's points together
in increasing joint order, and number untracked people -1, -2, ... in order.

3D clouds of skeletons with a predicted uncertainty (``Skeleton3D.covariance_world_m2``)
carry seven more float32 fields (``UNCERTAINTY_FIELDS``, ``point_step = 52``):

========== ======= ====== ===========================================================
sigma_m    float32 24     square root of the covariance's largest eigenvalue, metres
cov_xx     float32 28     covariance of the joint's error in world axes, m^2 ...
cov_yy     float32 32
cov_zz     float32 36
cov_xy     float32 40
cov_xz     float32 44
cov_yz     float32 48     ... upper triangle (the matrix is symmetric)
========== ======= ====== ===========================================================

A point whose covariance is unknown (a skeleton without one in a cloud where others
have it) has ``sigma_m = 0`` and all ``cov_* = 0``; a known covariance is positive
definite, so ``sigma_m > 0`` tells them apart. Clouds without any covariance do not
have the fields (the 24-byte layout above).

Readers (:func:`read_skeleton_points`) take the fields by name and offset, so
extra fields, padding (larger ``point_step``), big-endian data, ``height > 1``
and other numeric field types are accepted.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from rumpl_ros.skeleton import NUM_JOINTS

from ._fields import as_bool, as_int, as_sequence, as_str, as_uint8_buffer, get, header_stamp_frame
from .errors import AdapterError
from .factory import MessageFactory, new_header

__all__ = [
    "POINT_DTYPE",
    "POINT_FIELDS",
    "POINT_STEP",
    "UNCERTAINTY_FIELDS",
    "UNCERTAINTY_POINT_DTYPE",
    "UNCERTAINTY_POINT_STEP",
    "VIEWS_FIELD",
    "SkeletonPoints",
    "covariance_fields",
    "group_by_person",
    "person_rows",
    "read_skeleton_points",
    "skeleton_points_message",
]

#: ``sensor_msgs/PointField`` datatype codes.
_INT8, _UINT8, _INT16, _UINT16, _INT32, _UINT32, _FLOAT32, _FLOAT64 = range(1, 9)
_POINTFIELD_NUMPY = {
    _INT8: "i1",
    _UINT8: "u1",
    _INT16: "i2",
    _UINT16: "u2",
    _INT32: "i4",
    _UINT32: "u4",
    _FLOAT32: "f4",
    _FLOAT64: "f8",
}
_FLOAT_TYPES = (_FLOAT32, _FLOAT64)
_INT_TYPES = (_INT8, _UINT8, _INT16, _UINT16, _INT32, _UINT32)

#: ``(name, offset, datatype)`` of each field, in order.
POINT_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("x", 0, _FLOAT32),
    ("y", 4, _FLOAT32),
    ("z", 8, _FLOAT32),
    ("confidence", 12, _FLOAT32),
    ("person", 16, _INT32),
    ("joint", 20, _INT32),
)
POINT_STEP = 24
#: numpy structured dtype of one point as written.
POINT_DTYPE = np.dtype(
    {
        "names": [name for name, _, _ in POINT_FIELDS],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<i4", "<i4"],
        "offsets": [offset for _, offset, _ in POINT_FIELDS],
        "itemsize": POINT_STEP,
    }
)

#: The optional uncertainty fields after ``joint``: ``(name, offset, datatype)``; the ``cov_*`` are the
#: upper triangle of the joint's error covariance in the cloud's frame (m^2), ``sigma_m`` the square root
#: of its largest eigenvalue (m); all 0 where unknown.
UNCERTAINTY_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("sigma_m", 24, _FLOAT32),
    ("cov_xx", 28, _FLOAT32),
    ("cov_yy", 32, _FLOAT32),
    ("cov_zz", 36, _FLOAT32),
    ("cov_xy", 40, _FLOAT32),
    ("cov_xz", 44, _FLOAT32),
    ("cov_yz", 48, _FLOAT32),
)
UNCERTAINTY_POINT_STEP = 52
#: numpy structured dtype of one point with the uncertainty fields, as written.
UNCERTAINTY_POINT_DTYPE = np.dtype(
    {
        "names": [name for name, _, _ in POINT_FIELDS + UNCERTAINTY_FIELDS],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<i4", "<i4"] + ["<f4"] * len(UNCERTAINTY_FIELDS),
        "offsets": [offset for _, offset, _ in POINT_FIELDS + UNCERTAINTY_FIELDS],
        "itemsize": UNCERTAINTY_POINT_STEP,
    }
)
#: The optional person-level field after the others (after ``joint``, or after ``cov_yz``): int32, the cameras
#: the point's person was lifted from (1: a single-view person, its depth from its track or a body-size prior).
VIEWS_FIELD = "views"
#: The fields that hold one number per point (``count`` 1).
_SCALAR_FIELDS = frozenset(name for name, _, _ in POINT_FIELDS + UNCERTAINTY_FIELDS)

#: ``cov_*`` field -> (row, column) of the covariance matrix.
_COV_INDEX = {"cov_xx": (0, 0), "cov_yy": (1, 1), "cov_zz": (2, 2), "cov_xy": (0, 1), "cov_xz": (0, 2),
              "cov_yz": (1, 2)}

#: Upper bound on points in one message (10,000 people of 17 joints).
MAX_POINTS = 10_000 * NUM_JOINTS


class SkeletonPoints(NamedTuple):
    """The points of a structured skeleton cloud, as read.

    Attributes:
        stamp_ns: ``header.stamp``, integer nanoseconds.
        frame_id: ``header.frame_id`` (world frame, or camera optical frame for 2D).
        xyz: (N, 3) float64 coordinates (metres, or pixels with z = 0).
        confidence: (N,) float64.
        person: (N,) int64 track ids (negative: untracked).
        joint: (N,) int64 COCO-17 indices, checked to be in 0..16.
        covariance: (N, 3, 3) float64 covariance of each point's error (m^2, the cloud's axes),
            NaN where unknown (``sigma_m = 0``, all ``cov_* = 0``, or not finite or not positive
            semi-definite), or ``None`` when the cloud has no ``cov_*`` fields.
        views: (N,) int64 cameras each point's person was lifted from (``VIEWS_FIELD``), or ``None``
            when the cloud has no such field.
    """

    stamp_ns: int
    frame_id: str
    xyz: np.ndarray
    confidence: np.ndarray
    person: np.ndarray
    joint: np.ndarray
    covariance: np.ndarray | None = None
    views: np.ndarray | None = None


def covariance_fields(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma_m (N,), upper (N, 6) xx, yy, zz, xy, xz, yz)`` of (N, 3, 3) covariances, m^2.

    A covariance that is not finite (in float32), or not positive semi-definite with a positive largest
    eigenvalue, is *unknown*: 0 everywhere (``sigma_m = 0``). The matrix is symmetrised first (its
    mean with its transpose); tiny negative eigenvalues (rounding, below 1e-9 of the largest) are accepted.
    """
    cov = np.asarray(covariance, dtype=np.float64).reshape(-1, 3, 3)
    with np.errstate(over="ignore", invalid="ignore"):
        ok = np.all(np.isfinite(cov.astype(np.float32)), axis=(-2, -1))
    sym = 0.5 * (np.where(ok[:, None, None], cov, 0.0) + np.swapaxes(np.where(ok[:, None, None], cov, 0.0), -1, -2))
    lam = np.linalg.eigvalsh(sym) if len(sym) else np.zeros((0, 3))
    ok &= (lam[:, -1] > 0) & (lam[:, 0] >= -1e-9 * np.abs(lam[:, -1]))
    sigma = np.where(ok, np.sqrt(np.clip(lam[:, -1], 0.0, None)), 0.0)
    upper = np.stack([sym[:, r, c] for r, c in _COV_INDEX.values()], axis=-1)
    return sigma, np.where(ok[:, None], upper, 0.0)


def skeleton_points_message(
    factory: MessageFactory,
    *,
    stamp_ns: int,
    frame_id: str,
    xyz: np.ndarray,
    confidence: np.ndarray,
    person: np.ndarray,
    joint: np.ndarray,
    covariance: np.ndarray | None = None,
    views: np.ndarray | None = None,
) -> Any:
    """A ``sensor_msgs/PointCloud2`` in the structured skeleton layout.

    Args:
        factory: message factory (:class:`~msg_adapters.RclpyTypes` or :class:`~msg_adapters.RosbagsTypes`).
        stamp_ns: header stamp, integer nanoseconds.
        frame_id: header frame id.
        xyz: (N, 3) coordinates; must be finite in float32.
        confidence: (N,) confidence; person: (N,) int32 ids; joint: (N,) indices 0..16.
        covariance: (N, 3, 3) covariance of each point's error, m^2 in the frame's axes (NaN rows:
            unknown), or ``None``: with it the cloud has the ``UNCERTAINTY_FIELDS`` (unknown and
            unusable rows written as 0, ``covariance_fields``), without it the 24-byte layout.
        views: (N,) cameras each point's person was lifted from (0..int32), or ``None``: with it the
            cloud ends with the int32 ``VIEWS_FIELD`` (4 more bytes per point).

    Raises:
        AdapterError: shapes disagree, a value is non-finite or out of range.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    n = xyz.shape[0]
    conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
    person = np.asarray(person, dtype=np.int64).reshape(-1)
    joint = np.asarray(joint, dtype=np.int64).reshape(-1)
    if not conf.shape[0] == person.shape[0] == joint.shape[0] == n:
        raise AdapterError(
            f"skeleton points: xyz {xyz.shape}, confidence {conf.shape}, person {person.shape}, joint {joint.shape} "
            "must all have N points"
        )
    if n > MAX_POINTS:
        raise AdapterError(f"skeleton points: {n} points, more than the {MAX_POINTS} allowed")
    if covariance is not None:
        covariance = np.asarray(covariance, dtype=np.float64)
        if covariance.shape != (n, 3, 3):
            raise AdapterError(f"skeleton points: covariance {covariance.shape} must be ({n}, 3, 3)")
    base = POINT_DTYPE if covariance is None else UNCERTAINTY_POINT_DTYPE
    if views is not None:
        views = np.asarray(views, dtype=np.int64).reshape(-1)
        if views.shape != (n,) or (n and (views.min() < 0 or views.max() > 2**31 - 1)):
            raise AdapterError(f"skeleton points: views {views.shape} must be ({n},) counts in 0..2^31-1")
        base = np.dtype({"names": [*base.names, VIEWS_FIELD],
                         "formats": [base.fields[f][0] for f in base.names] + ["<i4"],
                         "offsets": [base.fields[f][1] for f in base.names] + [base.itemsize],
                         "itemsize": base.itemsize + 4})
    points = np.zeros(n, dtype=base)
    with np.errstate(over="ignore", invalid="ignore"):
        for axis, name in enumerate("xyz"):
            points[name] = xyz[:, axis]
        points["confidence"] = conf
    if not all(np.all(np.isfinite(points[name])) for name in ("x", "y", "z", "confidence")):
        raise AdapterError("skeleton points: non-finite coordinate or confidence (in float32)")
    if person.size and (person.min() < -(2**31) or person.max() > 2**31 - 1):
        raise AdapterError("skeleton points: person id does not fit int32")
    if joint.size and (joint.min() < 0 or joint.max() >= NUM_JOINTS):
        raise AdapterError(f"skeleton points: joint index outside 0..{NUM_JOINTS - 1}")
    points["person"] = person
    points["joint"] = joint
    layout, step = POINT_FIELDS, POINT_STEP
    if covariance is not None:
        sigma, upper = covariance_fields(covariance)
        points["sigma_m"] = sigma
        for k, name in enumerate(_COV_INDEX):
            points[name] = upper[:, k]
        layout, step = POINT_FIELDS + UNCERTAINTY_FIELDS, UNCERTAINTY_POINT_STEP
    if views is not None:
        points[VIEWS_FIELD] = views
        layout, step = (*layout, (VIEWS_FIELD, step, _INT32)), step + 4
    header = new_header(factory, stamp_ns, frame_id)
    fields = [
        factory.new("sensor_msgs/msg/PointField", name=name, offset=offset, datatype=datatype, count=1)
        for name, offset, datatype in layout
    ]
    return factory.new(
        "sensor_msgs/msg/PointCloud2",
        header=header,
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=step,
        row_step=step * n,
        data=factory.uint8_array(points.tobytes()),
        is_dense=True,
    )


def _field_layout(msg: Any, path: str) -> dict[str, tuple[int, int]]:
    fields = as_sequence(get(msg, "fields", path), f"{path}.fields", max_len=1024)
    layout: dict[str, tuple[int, int]] = {}
    for i, field in enumerate(fields):
        where = f"{path}.fields[{i}]"
        name = as_str(get(field, "name", where), f"{where}.name")
        offset = as_int(get(field, "offset", where), f"{where}.offset", lo=0, hi=2**32 - 1)
        datatype = as_int(get(field, "datatype", where), f"{where}.datatype", lo=0, hi=255)
        count = as_int(get(field, "count", where), f"{where}.count", lo=0, hi=2**32 - 1)
        if name in layout:
            raise AdapterError(f"{where}: field {name!r} appears twice")
        layout[name] = (offset, datatype)
        if name in _SCALAR_FIELDS and count != 1:
            raise AdapterError(f"{where}: field {name!r} has count {count}, expected 1")
    for name, _, _ in POINT_FIELDS:
        if name not in layout:
            found = ", ".join(layout) or "none"
            raise AdapterError(
                f"{path}: not a skeleton cloud: no field {name!r} (fields: {found}); see docs/messages.md"
            )
        datatype = layout[name][1]
        wanted = _INT_TYPES if name in ("person", "joint") else _FLOAT_TYPES
        if datatype not in wanted:
            raise AdapterError(f"{path}: field {name!r} has PointField datatype {datatype}, expected one of {wanted}")
    if VIEWS_FIELD in layout and layout[VIEWS_FIELD][1] not in _INT_TYPES:
        raise AdapterError(f"{path}: field {VIEWS_FIELD!r} has PointField datatype {layout[VIEWS_FIELD][1]}, "
                           f"expected one of {_INT_TYPES}")
    for name, _, _ in UNCERTAINTY_FIELDS:
        if name in layout and layout[name][1] not in _FLOAT_TYPES:
            raise AdapterError(f"{path}: field {name!r} has PointField datatype {layout[name][1]}, expected one of "
                               f"{_FLOAT_TYPES}")
    return layout


def read_skeleton_points(msg: Any, path: str = "PointCloud2") -> SkeletonPoints:
    """Read a structured skeleton cloud (any object with ``PointCloud2``'s fields).

    Raises:
        AdapterError: a field is missing or ill-typed, sizes disagree with the
            buffer, or a joint index is outside 0..16. Non-finite values are
            returned as they are (callers treat them as missing).
    """
    stamp_ns, frame_id = header_stamp_frame(msg, path)
    height = as_int(get(msg, "height", path), f"{path}.height", lo=0, hi=2**32 - 1)
    width = as_int(get(msg, "width", path), f"{path}.width", lo=0, hi=2**32 - 1)
    point_step = as_int(get(msg, "point_step", path), f"{path}.point_step", lo=0, hi=2**32 - 1)
    row_step = as_int(get(msg, "row_step", path), f"{path}.row_step", lo=0, hi=2**32 - 1)
    big_endian = as_bool(get(msg, "is_bigendian", path), f"{path}.is_bigendian")
    data = as_uint8_buffer(get(msg, "data", path), f"{path}.data")
    layout = _field_layout(msg, path)
    n = height * width
    if n > MAX_POINTS:
        raise AdapterError(f"{path}: {height} x {width} points, more than the {MAX_POINTS} allowed")
    for name, (offset, datatype) in layout.items():
        size = np.dtype(_POINTFIELD_NUMPY.get(datatype, "u1")).itemsize
        if name in _SCALAR_FIELDS | {VIEWS_FIELD} and offset + size > point_step:
            raise AdapterError(f"{path}: field {name!r} (offset {offset}) does not fit point_step {point_step}")
    if n and row_step < width * point_step:
        raise AdapterError(f"{path}: row_step {row_step} < width {width} * point_step {point_step}")
    if data.size != row_step * height:
        raise AdapterError(f"{path}: data has {data.size} bytes, expected row_step {row_step} * height {height}")
    if n and row_step != width * point_step:
        data = data.reshape(height, row_step)[:, : width * point_step].reshape(-1)
    order = ">" if big_endian else "<"
    with_cov = all(name in layout for name in _COV_INDEX)
    names = [name for name, _, _ in POINT_FIELDS] + (list(_COV_INDEX) if with_cov else []) + (
        [VIEWS_FIELD] if VIEWS_FIELD in layout else [])
    dtype = np.dtype(
        {
            "names": names,
            "formats": [order + _POINTFIELD_NUMPY[layout[name][1]] for name in names],
            "offsets": [layout[name][0] for name in names],
            "itemsize": max(point_step, 1),
        }
    )
    points = np.frombuffer(np.ascontiguousarray(data).tobytes(), dtype=dtype, count=n) if n else np.zeros(0, dtype)
    joint = points["joint"].astype(np.int64)
    bad = (joint < 0) | (joint >= NUM_JOINTS)
    if np.any(bad):
        raise AdapterError(
            f"{path}: joint index {int(joint[bad][0])} at point {int(np.flatnonzero(bad)[0])} is outside "
            f"0..{NUM_JOINTS - 1} (COCO-17)"
        )
    xyz = np.stack([points[a].astype(np.float64) for a in "xyz"], axis=-1).reshape(n, 3)
    covariance = None
    if with_cov:
        covariance = np.zeros((n, 3, 3))
        for name, (r, c) in _COV_INDEX.items():
            covariance[:, r, c] = covariance[:, c, r] = points[name].astype(np.float64)
        known = np.all(np.isfinite(covariance), axis=(-2, -1))
        lam = np.linalg.eigvalsh(np.where(known[:, None, None], covariance, 0.0)) if n else np.zeros((0, 3))
        known &= (lam[:, -1] > 0) & (lam[:, 0] >= -1e-6 * np.abs(lam[:, -1]))  # (float32 rounding)
        covariance[~known] = np.nan
    return SkeletonPoints(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        xyz=xyz,
        confidence=points["confidence"].astype(np.float64),
        person=points["person"].astype(np.int64),
        joint=joint,
        covariance=covariance,
        views=points[VIEWS_FIELD].astype(np.int64) if VIEWS_FIELD in layout else None,
    )


def person_rows(points: SkeletonPoints, path: str = "PointCloud2") -> tuple[np.ndarray, np.ndarray]:
    """``(persons (P,), row (N,))``: the person ids in order of first appearance, and each point's
    index into them.

    Raises:
        AdapterError: one person has the same joint twice.
    """
    person = np.asarray(points.person, dtype=np.int64)
    step = np.diff(person)
    if person.size and (np.all(step >= 0) or np.all(step <= 0)):  # (what the writers give: one run per person)
        change = np.empty(person.size, dtype=bool)
        change[0] = True
        np.not_equal(step, 0, out=change[1:])
        row = np.cumsum(change) - 1
        key = row * NUM_JOINTS + points.joint
        if np.all(key[1:] > key[:-1]):  # no joint twice
            return person[change], row
    ids, first, inverse = np.unique(person, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    row = rank[inverse.reshape(-1)]
    key = row * NUM_JOINTS + points.joint
    if np.unique(key).size != key.size:
        keys, counts = np.unique(key, return_counts=True)
        dup = int(keys[counts > 1][0])
        raise AdapterError(f"{path}: person {int(ids[order][dup // NUM_JOINTS])} has joint "
                           f"{dup % NUM_JOINTS} more than once")
    return ids[order], row


def group_by_person(points: SkeletonPoints, path: str = "PointCloud2") -> list[tuple[int, np.ndarray]]:
    """``[(person, indices), ...]`` in order of first appearance.

    Raises:
        AdapterError: one person has the same joint twice.
    """
    persons, row = person_rows(points, path)
    return [(int(pid), np.flatnonzero(row == r)) for r, pid in enumerate(persons.tolist())]
