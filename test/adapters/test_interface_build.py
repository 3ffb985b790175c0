"""Interface packages yolo_msgs / hri_msgs: generated sources, environment, and a real colcon build.

The build itself (``test_built_packages_work_with_adapters``) takes about 1.5 min
on two cores the first time and is cached after that; it skips, printing the
reason, where the venv lacks the ament_cmake / rosidl wheels or a compiler.
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

from msg_adapters.errors import InterfaceBuildUnavailableError
from msg_adapters.interface_build import (
    build_interface_packages,
    ensure_wheel_include_dirs,
    interface_build_problem,
    interface_environment,
    write_interface_packages,
)


def test_generated_packages_are_valid(tmp_path: Path) -> None:
    from catkin_pkg.package import parse_package

    folders = write_interface_packages(tmp_path)
    assert [f.name for f in folders] == ["hri_msgs", "yolo_msgs"]
    for folder in folders:
        package = parse_package(str(folder / "package.xml"))  # rejects invalid maintainer e-mails
        assert package.name == folder.name
        assert package.get_build_type() == "ament_cmake"
        assert "rosidl_interface_packages" in [g.name for g in package.member_of_groups]
        cmake = (folder / "CMakeLists.txt").read_text()
        assert "rosidl_generate_interfaces(${PROJECT_NAME}" in cmake
        for msg in sorted((folder / "msg").glob("*.msg")):
            assert f'"msg/{msg.name}"' in cmake
    yolo_cmake = (tmp_path / "yolo_msgs" / "CMakeLists.txt").read_text()
    assert "DEPENDENCIES geometry_msgs std_msgs" in yolo_cmake
    assert len(list((tmp_path / "yolo_msgs" / "msg").glob("*.msg"))) == 12


def test_bare_prefix_gives_a_reason(tmp_path: Path) -> None:
    reason = interface_build_problem(tmp_path)
    assert reason is not None and "no colcon" in reason and "no Python" in reason
    with pytest.raises(InterfaceBuildUnavailableError, match="no colcon") as info:
        build_interface_packages(tmp_path / "ws", tmp_path)
    assert info.value.reason == reason


def test_interface_environment_prepends(tmp_path: Path) -> None:
    site = tmp_path / "lib" / "python3.11" / "site-packages"
    site.mkdir(parents=True)
    env = interface_environment(
        tmp_path, Path("/venv"), base={"PYTHONPATH": "/a", "LD_LIBRARY_PATH": "", "AMENT_PREFIX_PATH": "/x"}
    )
    assert env["AMENT_PREFIX_PATH"] == f"{tmp_path}:/venv:/x"
    assert env["PYTHONPATH"] == f"{site}:/a"
    assert env["LD_LIBRARY_PATH"] == str(tmp_path / "lib")


def _fake_prefix(tmp_path: Path, include_dir: Path) -> Path:
    prefix = tmp_path / "venv"
    (prefix / "bin").mkdir(parents=True)
    (prefix / "bin" / "python").symlink_to(sys.executable)
    cmake = prefix / "share" / "std_msgs" / "cmake"
    cmake.mkdir(parents=True)
    (cmake / "export_std_msgs__rosidl_generator_pyExport.cmake").write_text(
        "set_target_properties(std_msgs::std_msgs__rosidl_generator_py PROPERTIES\n"
        f'  INTERFACE_INCLUDE_DIRECTORIES "{include_dir};${{_IMPORT_PREFIX}}/include/std_msgs"\n)\n'
    )
    return prefix


def test_ensure_wheel_include_dirs_links_python_headers(tmp_path: Path) -> None:
    wanted = tmp_path / "opt" / "python" / "cp311-cp311" / "include" / "python3.11"
    prefix = _fake_prefix(tmp_path, wanted)
    assert ensure_wheel_include_dirs(prefix) == [wanted]
    assert wanted.is_symlink() and (wanted / "Python.h").is_file()
    assert wanted.resolve() == Path(sysconfig.get_paths()["include"]).resolve()
    assert ensure_wheel_include_dirs(prefix) == []  # already there


def test_ensure_wheel_include_dirs_explains_failure(tmp_path: Path) -> None:
    (tmp_path / "blocker").write_text("a file where a folder must go")
    prefix = _fake_prefix(tmp_path, tmp_path / "blocker" / "include" / "python3.11")
    with pytest.raises(InterfaceBuildUnavailableError, match=r"cannot be created: .*as root: mkdir -p"):
        ensure_wheel_include_dirs(prefix)


CHECK_SCRIPT = textwrap.dedent(
    """
    import json

    import numpy as np
    from hri_msgs.msg import Skeleton2D
    from rclpy.serialization import deserialize_message, serialize_message
    from yolo_msgs.msg import DetectionArray, Detection, KeyPoint2D

    from msg_adapters import (
        RclpyTypes, detections2d_to_yolo, hri_skeleton2d_to_detections2d, skeleton_frame_to_yolo3d,
        yolo3d_to_skeleton_frame, yolo_to_detections2d,
    )
    from rumpl_ros.types import Skeleton3D, SkeletonFrame

    def cycle(msg):
        return deserialize_message(serialize_message(msg), type(msg))

    msg = DetectionArray()
    msg.header.frame_id = "cam0_optical"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 5, 7
    det = Detection(class_id=0, class_name="person", id="12", score=0.8)
    for kid, x, y, score in [(1, 100.0, 50.0, 0.9), (17, 320.5, 470.25, 0.3)]:
        kp = KeyPoint2D(id=kid, score=score)
        kp.point.x, kp.point.y = x, y
        det.keypoints.data.append(kp)
    msg.detections.append(det)
    yolo = yolo_to_detections2d(cycle(msg))
    again = yolo_to_detections2d(cycle(detections2d_to_yolo(yolo, RclpyTypes())))

    skeleton = Skeleton2D()
    skeleton.header.frame_id = "cam0_optical"
    skeleton.skeleton[Skeleton2D.NOSE].x, skeleton.skeleton[Skeleton2D.NOSE].y = 0.5, 0.25
    skeleton.skeleton[Skeleton2D.NOSE].c = 0.9
    skeleton.skeleton[Skeleton2D.LEFT_EAR].x, skeleton.skeleton[Skeleton2D.LEFT_EAR].y = 0.6, 0.2
    skeleton.skeleton[Skeleton2D.LEFT_EAR].c = 0.7
    hri = hri_skeleton2d_to_detections2d(cycle(skeleton), image_size=(640, 480), track_id="b1")

    joints = np.zeros((17, 3)); joints[:, 0] = np.arange(17)
    frame = SkeletonFrame(5_000_000_007, "world", (Skeleton3D(joints, np.full(17, 0.5), np.ones(17, bool), 3),))
    back = yolo3d_to_skeleton_frame(cycle(skeleton_frame_to_yolo3d(frame, RclpyTypes())))

    print(json.dumps({
        "skeleton_len": len(Skeleton2D().skeleton),
        "yolo_stamp": yolo.stamp_ns,
        "yolo_ids": list(yolo.track_ids),
        "yolo_nose": yolo.pixels[0, 0].tolist(),
        "yolo_ankle": yolo.pixels[0, 16].tolist(),
        "yolo_valid": int((yolo.confidence > 0).sum()),
        "yolo_again_equal": bool(np.allclose(again.pixels, yolo.pixels, equal_nan=True)),
        "hri_nose": hri.pixels[0, 0].tolist(),
        "hri_left_ear": hri.pixels[0, 3].tolist(),
        "hri_ids": list(hri.track_ids),
        "yolo3d_x": back.skeletons[0].joints_world_m[:, 0].tolist(),
        "yolo3d_id": back.skeletons[0].person_id,
        "yolo3d_frame": back.frame_id,
    }))
    """
)


@pytest.mark.slow
def test_built_packages_work_with_adapters(interface_prefix: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-c", CHECK_SCRIPT],
        env=interface_environment(interface_prefix, Path(sys.prefix)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    got = json.loads(result.stdout.strip().splitlines()[-1])
    assert got["skeleton_len"] == 18
    assert got["yolo_stamp"] == 5_000_000_007 and got["yolo_ids"] == ["12"]
    assert got["yolo_nose"] == [100.0, 50.0] and got["yolo_ankle"] == [320.5, 470.25]
    assert got["yolo_valid"] == 2 and got["yolo_again_equal"]
    assert got["hri_nose"] == pytest.approx([320.0, 120.0]) and got["hri_left_ear"] == pytest.approx([384.0, 96.0])
    assert got["hri_ids"] == ["b1"]
    assert got["yolo3d_x"] == pytest.approx(list(range(17))) and got["yolo3d_id"] == 3
    assert got["yolo3d_frame"] == "world"
