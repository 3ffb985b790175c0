"""Acclaim ASF (skeleton) / AMC (motion) reader and forward kinematics.

Conventions (Acclaim, as used by the CMU database):

* ``:units length L`` means one file unit is ``1 / L`` inch, so metres = units · 0.0254 / L
  (``L = 0.45`` -> 0.056444 m). Angles are degrees unless ``angle rad``.
* A bone has a rest ``direction`` (unit vector, world rest axes), a ``length`` and an ``axis``
  ``ax ay az ORDER`` from which ``C`` is built (``ORDER = XYZ`` -> ``C = Rz·Ry·Rx``, x first).
  Its ``dof`` is a subset of ``rx ry rz``; AMC values follow the dof order and the local motion
  is ``M = Rz·Ry·Rx`` over the present axes.
* World rotation of a bone: ``R[b] = R[parent] · C · M · C^-1``. The root uses its
  ``orientation`` for ``C`` and ``order TX TY TZ RX RY RZ`` for its AMC values.
* A bone's joint position is the **end** of the bone: ``p[b] = p[parent] + R[b] · length · direction``
  (the root's position is its translation).

Positions stay in file units and axes; :mod:`rumpl_ros.synth.motion` converts them.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from .kinematics import KinematicTree, MotionFormatError, euler_to_matrix

__all__ = ["AmcData", "AsfBone", "AsfSkeleton", "amc_forward_kinematics", "read_amc", "read_asf"]

_ROT_DOFS = ("rx", "ry", "rz")


class AsfBone(NamedTuple):
    """One ASF bone.

    Attributes:
        name: bone name.
        direction: ``(3,)`` unit rest direction in world rest axes.
        length: bone length in file units.
        axis_deg: ``(3,)`` axis angles in degrees, in the order of ``axis_order``.
        axis_order: e.g. ``"XYZ"``.
        dof: degrees of freedom in AMC value order, e.g. ``("rx", "rz")``.
    """

    name: str
    direction: np.ndarray
    length: float
    axis_deg: np.ndarray
    axis_order: str
    dof: tuple[str, ...]


class AsfSkeleton(NamedTuple):
    """A parsed ASF file.

    Attributes:
        tree: hierarchy with ``"root"`` at index 0 then the bones in topological order.
        bones: per tree joint, its bone (index 0, the root, has a zero-length pseudo bone).
        root_order: AMC value order of the root, e.g. ``("tx", "ty", "tz", "rx", "ry", "rz")``.
        root_axis: rotation order of the root, e.g. ``"XYZ"``.
        root_position: ``(3,)`` rest root position, file units.
        root_orientation_deg: ``(3,)`` root ``orientation`` angles.
        length_unit_m: metres per file length unit (``0.0254 / length``).
        angles_in_degrees: ``False`` when ``:units angle rad``.
    """

    tree: KinematicTree
    bones: tuple[AsfBone, ...]
    root_order: tuple[str, ...]
    root_axis: str
    root_position: np.ndarray
    root_orientation_deg: np.ndarray
    length_unit_m: float
    angles_in_degrees: bool


class AmcData(NamedTuple):
    """Parsed AMC values.

    Attributes:
        values: per tree joint (as in the skeleton), ``(F, n_dof)`` values in dof order;
            root: ``(F, 6)`` in ``root_order``; bones without dof: ``(F, 0)``.
        num_frames: ``F``.
    """

    values: tuple[np.ndarray, ...]
    num_frames: int


def _sections(path: Path) -> dict[str, list[list[str]]]:
    """Split an ASF into ``{":section": [tokens per line]}``."""
    sections: dict[str, list[list[str]]] = {}
    current: list[list[str]] | None = None
    for raw in path.read_text(encoding="utf-8", errors="replace").splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            key, *rest = line.split()
            current = sections.setdefault(key.lower(), [])
            if rest:
                current.append(rest)
            continue
        if current is not None:
            current.append(line.split())
    return sections


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file.

    Raises:
        MotionFormatError: malformed file (message names the file).
        OSError: unreadable file.
    """
    path = Path(path)
    try:
        return _read_asf(path)
    except MotionFormatError:
        raise
    except (KeyError, IndexError, ValueError) as exc:
        raise MotionFormatError(f"{path}: malformed ASF: {exc!r}") from None


def _read_asf(path: Path) -> AsfSkeleton:
    sec = _sections(path)
    units = {line[0].lower(): line[1] for line in sec.get(":units", []) if len(line) >= 2}
    length_unit_m = 0.0254 / float(units.get("length", "1.0"))
    in_degrees = units.get("angle", "deg").lower().startswith("deg")

    root = {line[0].lower(): line[1:] for line in sec[":root"]}
    root_order = tuple(t.lower() for t in root.get("order", ["TX", "TY", "TZ", "RX", "RY", "RZ"]))
    root_axis = root.get("axis", ["XYZ"])[0].upper()
    root_position = np.array([float(v) for v in root.get("position", ["0", "0", "0"])])
    root_orient = np.array([float(v) for v in root.get("orientation", ["0", "0", "0"])])

    bones: dict[str, AsfBone] = {}
    block: dict[str, list[str]] | None = None
    last_key = ""
    for line in sec[":bonedata"]:
        key = line[0].lower()
        if key == "begin":
            block = {}
        elif key == "end":
            if block is None:
                raise MotionFormatError(f"{path}: 'end' without 'begin' in :bonedata")
            bone = _make_bone(path, block, in_degrees)
            bones[bone.name] = bone
            block = None
        elif block is not None:
            if key == "limits" or (line[0].startswith("(") and last_key == "limits"):
                last_key = "limits"
                continue
            block[key] = line[1:]
            last_key = key

    children: dict[str, list[str]] = {}
    for line in sec.get(":hierarchy", []):
        if line[0].lower() in ("begin", "end"):
            continue
        children.setdefault(line[0], []).extend(line[1:])
    names = ["root"]
    parents = [-1]
    queue = ["root"]
    while queue:
        parent = queue.pop(0)
        for child in children.get(parent, []):
            if child not in bones:
                raise MotionFormatError(f"{path}: hierarchy names unknown bone {child!r}")
            if child in names:
                raise MotionFormatError(f"{path}: bone {child!r} appears twice in the hierarchy")
            names.append(child)
            parents.append(names.index(parent))
            queue.append(child)
    root_bone = AsfBone("root", np.zeros(3), 0.0, np.zeros(3), "XYZ", ())
    return AsfSkeleton(
        tree=KinematicTree(tuple(names), tuple(parents)),
        bones=(root_bone, *(bones[n] for n in names[1:])),
        root_order=root_order,
        root_axis=root_axis,
        root_position=root_position,
        root_orientation_deg=root_orient if in_degrees else np.rad2deg(root_orient),
        length_unit_m=length_unit_m,
        angles_in_degrees=in_degrees,
    )


def _make_bone(path: Path, block: dict[str, list[str]], in_degrees: bool) -> AsfBone:
    name = block["name"][0]
    direction = np.array([float(v) for v in block["direction"]])
    norm = np.linalg.norm(direction)
    if norm > 0:
        direction = direction / norm
    axis = block.get("axis", ["0", "0", "0", "XYZ"])
    axis_deg = np.array([float(v) for v in axis[:3]])
    if not in_degrees:
        axis_deg = np.rad2deg(axis_deg)
    dof = tuple(t.lower() for t in block.get("dof", []))
    unsupported = [d for d in dof if d not in _ROT_DOFS]
    if unsupported:
        raise MotionFormatError(f"{path}: bone {name!r}: unsupported dof {unsupported}")
    return AsfBone(name, direction, float(block["length"][0]), axis_deg, axis[3].upper(), dof)


def _dof_count(skeleton: AsfSkeleton) -> dict[str, int]:
    counts = {b.name: len(b.dof) for b in skeleton.bones[1:]}
    counts["root"] = len(skeleton.root_order)
    return counts


def read_amc(path: str | Path, skeleton: AsfSkeleton) -> AmcData:
    """Parse an AMC motion file against its skeleton.

    Fast path: all frames list the same bones in the same order (true for CMU), so the
    whole file is converted to floats in one numpy call; otherwise falls back to a
    per-frame parse.

    Raises:
        MotionFormatError: malformed file or values that do not match the skeleton.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    body = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith(("#", ":"))]
    tokens = " ".join(body).split()
    counts = _dof_count(skeleton)
    index = {n: j for j, n in enumerate(skeleton.tree.names)}
    if not tokens:
        raise MotionFormatError(f"{path}: no frames")
    # Layout of the first frame: frame number, then (name, values...)*.
    layout: list[tuple[str, int]] = []
    i = 1
    while i < len(tokens) and tokens[i] in counts:
        layout.append((tokens[i], i))
        i += 1 + counts[tokens[i]]
    per_frame = i
    if not layout:
        raise MotionFormatError(f"{path}: first frame lists no known bone (token {tokens[1:2]})")
    arr = np.asarray(tokens, dtype=object)
    fast = len(tokens) % per_frame == 0
    if fast:
        frames = arr.reshape(-1, per_frame)
        for name, pos in layout:
            if not np.all(frames[:, pos] == name):
                fast = False
                break
    if fast:
        num_frames = frames.shape[0]
        value_cols = [pos + 1 + k for name, pos in layout for k in range(counts[name])]
        try:
            numbers = frames[:, value_cols].astype(np.float64)
        except ValueError as exc:
            raise MotionFormatError(f"{path}: non-numeric AMC value: {exc}") from None
        values: list[np.ndarray] = [np.zeros((num_frames, counts[n])) for n in skeleton.tree.names]
        col = 0
        for name, _pos in layout:
            values[index[name]] = numbers[:, col : col + counts[name]]
            col += counts[name]
        return AmcData(tuple(values), num_frames)
    return _read_amc_slow(path, tokens, counts, skeleton)


def _read_amc_slow(path: Path, tokens: list[str], counts: dict[str, int], skeleton: AsfSkeleton) -> AmcData:
    frames: list[dict[str, list[float]]] = []
    i = 0
    try:
        while i < len(tokens):
            int(tokens[i])
            frame: dict[str, list[float]] = {}
            i += 1
            while i < len(tokens) and tokens[i] in counts:
                n = counts[tokens[i]]
                frame[tokens[i]] = [float(v) for v in tokens[i + 1 : i + 1 + n]]
                i += 1 + n
            frames.append(frame)
    except ValueError as exc:
        raise MotionFormatError(f"{path}: bad AMC token near position {i}: {exc}") from None
    values = []
    for name in skeleton.tree.names:
        rows = [f.get(name, [0.0] * counts[name]) for f in frames]
        if any(len(r) != counts[name] for r in rows):
            raise MotionFormatError(f"{path}: bone {name!r} has the wrong number of values")
        values.append(np.asarray(rows, dtype=np.float64).reshape(len(frames), counts[name]))
    return AmcData(tuple(values), len(frames))


def _axis_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """``C`` for an ASF axis: ``ORDER = XYZ`` -> ``Rz·Ry·Rx`` (first letter applied first)."""
    return euler_to_matrix(np.asarray(angles_deg)[::-1], order[::-1].lower())


def amc_forward_kinematics(
    skeleton: AsfSkeleton, motion: AmcData, frames: slice | np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World positions (bone ends) and rotations of every tree joint, file units and axes.

    Args:
        skeleton: the ASF.
        motion: the AMC values.
        frames: optional frame selection applied before kinematics.

    Returns:
        ``(positions (F, J, 3), rotations (F, J, 3, 3))``; joint 0 is the root.
    """
    sel = slice(None) if frames is None else frames
    values = [v[sel] for v in motion.values]
    num_frames = values[0].shape[0]
    num_joints = len(skeleton.tree.names)
    to_deg = 1.0 if skeleton.angles_in_degrees else 180.0 / np.pi
    positions = np.empty((num_frames, num_joints, 3))
    rotations = np.empty((num_frames, num_joints, 3, 3))

    order = skeleton.root_order
    root_vals = values[0]
    trans = np.tile(skeleton.root_position, (num_frames, 1))
    rot_angles = np.zeros((num_frames, 3))
    for k, ch in enumerate(order):
        if ch in ("tx", "ty", "tz"):
            trans[:, "xyz".index(ch[1])] += root_vals[:, k]
        elif ch in _ROT_DOFS:
            rot_angles[:, "xyz".index(ch[1])] = root_vals[:, k] * to_deg
    rot_axis = skeleton.root_axis.lower()
    root_motion = euler_to_matrix(rot_angles[:, ["xyz".index(a) for a in rot_axis]][:, ::-1], rot_axis[::-1])
    c_root = _axis_matrix(skeleton.root_orientation_deg, skeleton.root_axis)
    positions[:, 0] = trans
    rotations[:, 0] = c_root @ root_motion @ c_root.T

    for j in range(1, num_joints):
        bone = skeleton.bones[j]
        parent = skeleton.tree.parents[j]
        c = _axis_matrix(bone.axis_deg, bone.axis_order)
        if bone.dof:
            angles = values[j] * to_deg
            # M = Rz·Ry·Rx over the present axes, whatever order the dof were listed in.
            present = sorted(range(len(bone.dof)), key=lambda k: "zyx".index(bone.dof[k][1]))
            axes = "".join(bone.dof[k][1] for k in present)
            local = c @ euler_to_matrix(angles[:, present], axes) @ c.T
            rotations[:, j] = rotations[:, parent] @ local
        else:
            rotations[:, j] = rotations[:, parent]
        positions[:, j] = positions[:, parent] + rotations[:, j] @ (bone.length * bone.direction)
    return positions, rotations
