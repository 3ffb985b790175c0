"""Mocap parsers, forward kinematics and the CMU -> COCO-17 conversion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rumpl_ros.skeleton import joint_index
from rumpl_ros.synth.asf_amc import amc_forward_kinematics, read_amc, read_asf
from rumpl_ros.synth.bvh import bvh_forward_kinematics, read_bvh
from rumpl_ros.synth.kinematics import MotionFormatError, euler_to_matrix, rotation_x, rotation_z
from rumpl_ros.synth.motion import (
    DEFAULT_CMU_ROOT,
    SOURCE_TO_WORLD,
    Motion,
    _corpus_files,
    frames_per_subject,
    load_cmu_corpus,
    load_motion,
    resample_motion,
    split_subjects,
)

ROOT = DEFAULT_CMU_ROOT
needs_data = pytest.mark.skipif(not (ROOT / "asf_amc").is_dir(), reason=f"CMU data not found at {ROOT}")

TINY_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Arm
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 2 0 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: .0083333
1 2 3 0 0 0 0 0 0
0 0 0 90 0 0 0 0 90
"""

TINY_ASF = """:version 1.10
:name VICON
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name upper
     direction 0 1 0
     length 2
     axis 0 0 90  XYZ
    dof rx rz
    limits (-180.0 180.0)
           (-180.0 180.0)
  end
  begin
     id 2
     name lower
     direction 1 0 0
     length 1
     axis 0 0 0  XYZ
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""

TINY_AMC = """#!OML:ASF tiny
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
upper 0 0
2
root 0 0 0 0 90 0
upper 90 0
"""


def _write(path: Path, text: str, newline: str = "\n") -> Path:
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def test_euler_order_is_listed_order() -> None:
    angles = np.array([30.0, 0.0, 50.0])
    expected = rotation_z(np.deg2rad(30.0)) @ rotation_x(np.deg2rad(50.0))
    np.testing.assert_allclose(euler_to_matrix(angles, "zyx"), expected, atol=1e-12)


def test_source_to_world_is_proper_rotation() -> None:
    assert np.isclose(np.linalg.det(SOURCE_TO_WORLD), 1.0)
    left, up, forward = np.eye(3)  # source: x left, y up, z forward
    np.testing.assert_allclose(SOURCE_TO_WORLD @ forward, [1, 0, 0])  # REP-103 x forward
    np.testing.assert_allclose(SOURCE_TO_WORLD @ left, [0, 1, 0])  # y left
    np.testing.assert_allclose(SOURCE_TO_WORLD @ up, [0, 0, 1])  # z up


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_bvh_fk_known_answer(tmp_path: Path, newline: str) -> None:
    data = read_bvh(_write(tmp_path / "tiny.bvh", TINY_BVH, newline))
    assert data.tree.names == ("Hips", "Arm", "Arm/End")
    assert data.tree.parents == (-1, 0, 1)
    assert data.fps == pytest.approx(120.0, rel=1e-4)
    pos, _rot = bvh_forward_kinematics(data)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [2, 2, 3], [4, 2, 3]], atol=1e-9)
    # Frame 1: root Rz(90) maps +x to +y; Arm Rx(90) leaves its +x child offset alone.
    np.testing.assert_allclose(pos[1], [[0, 0, 0], [0, 1, 0], [0, 3, 0]], atol=1e-9)


def test_bvh_bad_value_count(tmp_path: Path) -> None:
    bad = TINY_BVH.replace("Frames: 2", "Frames: 3")
    with pytest.raises(MotionFormatError, match=r"tiny\.bvh: expected 3 frames"):
        read_bvh(_write(tmp_path / "tiny.bvh", bad))


def test_asf_amc_fk_known_answer(tmp_path: Path) -> None:
    skel = read_asf(_write(tmp_path / "99.asf", TINY_ASF, "\r\n"))
    assert skel.tree.names == ("root", "upper", "lower")
    assert skel.length_unit_m == pytest.approx(0.056444, abs=1e-6)
    assert skel.bones[1].dof == ("rx", "rz")
    motion = read_amc(_write(tmp_path / "99_01.amc", TINY_AMC, "\r\n"), skel)
    assert motion.num_frames == 2
    pos, _rot = amc_forward_kinematics(skel, motion)
    # Frame 0: rest pose, joint = bone end.
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, 4, 3], [2, 4, 3]], atol=1e-9)
    # Frame 1: rx = 90 about the bone's local x, which C = Rz(90) turns into world +y; the
    # upper bone (+y) is along that axis and does not move; the lower bone (+x) turns to -z.
    # Then the root's Ry(90) maps (0,2,0) -> (0,2,0) and the -z -> -x.
    np.testing.assert_allclose(pos[1], [[0, 0, 0], [0, 2, 0], [-1, 2, 0]], atol=1e-9)


def test_amc_wrong_bone_raises(tmp_path: Path) -> None:
    skel = read_asf(_write(tmp_path / "99.asf", TINY_ASF))
    with pytest.raises(MotionFormatError, match=r"99_01\.amc: non-numeric"):
        read_amc(_write(tmp_path / "99_01.amc", TINY_AMC.replace("upper 90 0", "upper 90 x")), skel)


def test_resample_integer_and_fractional() -> None:
    joints = np.zeros((120, 17, 3), np.float32)
    joints[:, 0, 0] = np.arange(120)
    m = Motion(joints, 120.0, "99", "01", "asf_amc")
    m30 = resample_motion(m, 30)
    assert m30.fps == 30.0 and len(m30.joints_world_m) == 30
    np.testing.assert_array_equal(m30.joints_world_m[:3, 0, 0], [0, 4, 8])
    m50 = resample_motion(m, 50)
    assert m50.fps == 50.0 and len(m50.joints_world_m) == 50
    assert resample_motion(m, 240) is m


def _check_body(m: Motion, walking: bool) -> None:
    x = m.joints_world_m.astype(np.float64)
    assert m.joints_world_m.dtype == np.float32 and x.shape[1:] == (17, 3)
    assert np.isfinite(x).all()
    ankle = np.minimum(x[:, 15, 2], x[:, 16, 2])
    assert 0.02 < np.median(ankle) < 0.2  # ankles near the floor (z = 0)
    eye_height = np.median(x[:, 1:3, 2].mean(1) - ankle)
    assert 1.3 < eye_height < 1.75  # eyes of a 1.5-1.9 m person, ankle to eye
    # Subject's left joints on the subject's left: forward = (left - right) x up.
    left = x[:, 5] - x[:, 6] + x[:, 11] - x[:, 12]
    forward = np.cross(left, [0.0, 0.0, 1.0])
    nose = x[:, 0] - 0.5 * (x[:, 3] + x[:, 4])
    assert np.mean(np.sum(forward * nose, axis=1) > 0) > 0.95
    if walking:  # and walking goes forward
        vel = np.gradient(x[:, 11:13].mean(1), axis=0)
        assert np.median(np.sum(vel * forward, axis=1)) > 0


@needs_data
def test_load_asf_amc_walk() -> None:
    m = load_motion(ROOT / "asf_amc/35/35_01.amc")
    assert (m.subject, m.trial, m.source, m.fps) == ("35", "01", "asf_amc", 120.0)
    assert len(m.joints_world_m) == 358
    _check_body(m, walking=True)


@needs_data
@pytest.mark.parametrize(
    ("rel", "frames", "source"),
    [
        ("bvh_iclone_ccbase/07/07_01.bvh", 157, "bvh_iclone_ccbase"),  # extra RL_BoneRoot
        ("bvh_iclone_ccbase/07/07_03.bvh", 207, "bvh_iclone_ccbase"),  # T-pose frame 0 dropped
        ("bvh_cgspeed_max/131/131_03.bvh", 1102, "bvh_cgspeed_max"),
    ],
)
def test_load_bvh_rigs(rel: str, frames: int, source: str) -> None:
    m = load_motion(ROOT / rel)
    assert m.source == source and len(m.joints_world_m) == frames
    _check_body(m, walking=source != "bvh_cgspeed_max")


@needs_data
def test_bvh_and_amc_of_01_01_agree() -> None:
    amc = load_motion(ROOT / "asf_amc/01/01_01.amc")
    bvh = load_motion(ROOT / "bvh_cgspeed_mb/01/01_01.bvh")
    assert bvh.source == "bvh_cgspeed_mb"
    assert amc.joints_world_m.shape == bvh.joints_world_m.shape  # rest frame 0 of the BVH dropped
    err = np.linalg.norm(amc.joints_world_m - bvh.joints_world_m, axis=-1)
    assert np.median(err[:, 11:]) < 1e-3  # legs: identical kinematics
    assert np.median(err) < 0.02  # upper body: thorax restored to within ~1 cm


@needs_data
def test_corpus_keeps_one_copy_of_each_trial() -> None:
    files = _corpus_files(ROOT)
    names = [p.stem for _f, p in files]
    assert len(names) == len(set(names)) == 82
    assert dict((p.stem, f) for f, p in files)["01_01"] == "asf_amc"


@needs_data
def test_split_is_disjoint_and_complete() -> None:
    split = split_subjects()
    parts = [set(split.train), set(split.val), set(split.test)]
    assert all(parts) and not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
    corpus = {p.stem.split("_")[0] for _f, p in _corpus_files(ROOT)}
    assert set().union(*parts) == corpus


@needs_data
def test_corpus_cache_round_trip(tmp_path: Path) -> None:
    first = load_cmu_corpus(ROOT, subjects=["35", "7"], target_fps=30, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == len(first) == 13
    again = load_cmu_corpus(ROOT, subjects=["35", "07"], target_fps=30, cache_dir=tmp_path)
    assert [m.name for m in again] == [m.name for m in first]
    for a, b in zip(first, again, strict=True):
        assert a.fps == b.fps == 30.0 and a.source == b.source
        np.testing.assert_array_equal(a.joints_world_m, b.joints_world_m)
    counts = frames_per_subject(first)
    assert counts["35"] == 90  # 358 frames at 120 fps -> every 4th
    assert joint_index("left_ankle") == 15


def test_corpus_empty_root(tmp_path: Path) -> None:
    with pytest.raises(MotionFormatError, match="no CMU trial"):
        load_cmu_corpus(tmp_path)
