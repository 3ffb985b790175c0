"""Build script for rumpl_ros (ament_python for colcon, plain setuptools for pip)."""

import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "rumpl_ros"
HERE = Path(__file__).resolve().parent


def _version() -> str:
    """The single version number, read from package.xml."""
    text = (HERE / "package.xml").read_text(encoding="utf-8")
    match = re.search(r"<version>([^<]+)</version>", text)
    if match is None:
        raise RuntimeError("package.xml has no <version>")
    return match.group(1).strip()


def _files(pattern: str) -> list[str]:
    return sorted(p for p in glob(pattern) if Path(p).is_file())


setup(
    name=PACKAGE,
    version=_version(),
    packages=find_packages(include=["rumpl_ros", "rumpl_ros.*", "msg_adapters", "msg_adapters.*"]),
    package_data={"msg_adapters": ["msg/*/*.msg"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", _files("config/*")),
        ("share/" + PACKAGE + "/resource/models", _files("resource/models/*")),
        ("share/" + PACKAGE + "/resource/bags", _files("resource/bags/*")),
        ("share/" + PACKAGE + "/resource/error_bank", _files("resource/error_bank/*")),
    ],
    install_requires=["setuptools"],
    # Optional MHP generator (rumpl mhp generate): pinned like requirements-mhp.txt; needs numpy<2,
    # so it cannot share an environment with the main requirements (numpy 2).
    extras_require={
        "mhp": [
            "anny==0.6.2",
            "mediapipe==0.10.21",
            "numpy==1.26.4",
            "protobuf==4.25.8",
            "torch==2.13.0",
            "PyYAML==6.0.4",
            "safetensors==0.8.0",
            "requests==2.34.2",
            "opencv-contrib-python==4.11.0.86",
            "scipy==1.17.1",
            "matplotlib==3.11.2",
            "tqdm==4.70.1",
        ],
    },
    zip_safe=False,
    maintainer="rumpl_ros maintainers",
    maintainer_email="rumpl-ros@example.com",
    description="Live multi-camera 3D human pose lifting (RUMPL) for ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "lifter_node = rumpl_ros.node:main",
            "rumpl = rumpl_ros.cli.main:main",
        ],
    },
)
