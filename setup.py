"""Build script for rumpl_ros (ament_python for colcon, plain setuptools for pip)."""

import re
import sys
from glob import glob
from pathlib import Path

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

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


# Optional C kernel of the lifter's preprocessing (rumpl_ros/native, loaded with ctypes; docs/geometry.md).
# Portable flags: no -march=native (the file must run on any x86-64), no -ffast-math and no FP
# contraction (its NaN / inf handling and rounding must follow the numpy code's); no errno from
# libm and no FP traps (neither changes a value) so that its loops vectorise.
_NATIVE_FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno", "-fno-trapping-math"]
NATIVE_EXTENSION = Extension(
    "rumpl_ros.native._lift_prep",
    sources=["rumpl_ros/native/lift_prep.c"],
    libraries=["m"] if sys.platform != "win32" else [],
)

# Optional C kernel of the undistortion of pixels_to_normalized_many (rumpl_ros/native/undistort.c,
# loaded with ctypes; docs/geometry.md): same portable flags as the preprocessing kernel.
UNDISTORT_EXTENSION = Extension(
    "rumpl_ros.native._undistort",
    sources=["rumpl_ros/native/undistort.c"],
    libraries=["m"] if sys.platform != "win32" else [],
)

# Optional C kernel of the multi-person association's pair costs (rumpl_ros/native/pair_costs.c,
# loaded with ctypes; docs/geometry.md): same portable flags as the preprocessing kernel.
PAIR_COSTS_EXTENSION = Extension(
    "rumpl_ros.native._pair_costs",
    sources=["rumpl_ros/native/pair_costs.c"],
    libraries=["m"] if sys.platform != "win32" else [],
)

# Optional C kernel of the multi-person association's cluster merges (rumpl_ros/native/clustering.c,
# loaded with ctypes; docs/geometry.md): same portable flags as the preprocessing kernel.
CLUSTERING_EXTENSION = Extension(
    "rumpl_ros.native._clustering",
    sources=["rumpl_ros/native/clustering.c"],
    libraries=["m"] if sys.platform != "win32" else [],
)

class OptionalBuildExt(build_ext):
    """``build_ext`` whose extensions are optional: a failed compile warns and the install goes on
    (``rumpl_ros.native`` then reports the kernel unavailable and the numpy code runs)."""

    def build_extensions(self) -> None:
        if self.compiler.compiler_type == "unix":
            for ext in self.extensions:
                ext.extra_compile_args = [*_NATIVE_FLAGS, *ext.extra_compile_args]
        super().build_extensions()

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # no compiler, no Python headers, ...
            self._warn(exc)

    def build_extension(self, ext: Extension) -> None:
        try:
            super().build_extension(ext)
        except Exception as exc:
            self._warn(exc, ext.name)

    @staticmethod
    def _warn(exc: Exception, name: str = "the C extensions") -> None:
        print(
            f"WARNING: could not build {name} ({type(exc).__name__}: {exc}); "
            "rumpl_ros works without it (numpy preprocessing instead, slower)",
            file=sys.stderr,
        )


setup(
    name=PACKAGE,
    version=_version(),
    packages=find_packages(include=["rumpl_ros", "rumpl_ros.*", "msg_adapters", "msg_adapters.*"]),
    package_data={"msg_adapters": ["msg/*/*.msg"]},
    ext_modules=[NATIVE_EXTENSION, UNDISTORT_EXTENSION, PAIR_COSTS_EXTENSION, CLUSTERING_EXTENSION],
    cmdclass={"build_ext": OptionalBuildExt},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", _files("config/*")),
        ("share/" + PACKAGE + "/launch", _files("launch/*.launch.py")),
        ("share/" + PACKAGE + "/rviz", _files("rviz/*.rviz")),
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
            "lifter_node = rumpl_ros.cli.lifter_node:main",
            "managed_lifter_node = rumpl_ros.cli.managed_lifter_node:main",
            "rumpl = rumpl_ros.cli.main:main",
        ],
    },
)
