"""``colcon build`` of this package into a throw-away workspace, then use the install.

What a ROS user does (``colcon build``, ``source install/setup.bash``,
``ros2 run rumpl_ros lifter_node``), with colcon from the venv instead of a ROS
installation. ``ros2 run PKG EXE`` runs ``<prefix>/lib/PKG/EXE``, so running
that file directly is the same check without ros2cli (not on PyPI).

The source is copied, not symlinked: the files git would ship (tracked, plus
untracked ones that are not ignored), so the venv, build trees and caches stay out.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "rumpl_ros"
VENV_BIN = Path(sys.executable).parent
IGNORED_WITHOUT_GIT = (".git", ".venv", "build", "install", "log", "*.egg-info", "__pycache__", ".*_cache", ".tmp")


def _source_files() -> list[Path] | None:
    """Paths relative to ROOT that git would ship, or None when git is unavailable."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        return None
    result = subprocess.run(
        [git, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    )
    return [Path(name) for name in result.stdout.decode().split("\0") if name]


def _copy_source(dest: Path) -> None:
    files = _source_files()
    if files is None:
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(*IGNORED_WITHOUT_GIT))
        return
    for relative in files:
        source = ROOT / relative
        if not source.is_file():  # deleted in the working tree but still in the index
            continue
        target = dest / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)


def _build_env(workspace: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["COLCON_HOME"] = str(workspace / ".colcon")  # no user defaults or mixins
    # ros-interfaces.md: the ROS wheels' prefix is the venv, not /opt/ros.
    env["AMENT_PREFIX_PATH"] = sys.prefix
    env["CMAKE_PREFIX_PATH"] = sys.prefix
    env.pop("COLCON_PREFIX_PATH", None)
    env.pop("PYTHONPATH", None)
    return env


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A colcon workspace with this package built and installed (default isolated layout)."""
    colcon = VENV_BIN / "colcon"
    if not colcon.exists():
        pytest.fail(f"colcon not found at {colcon}; it comes with requirements-dev.txt (run `make install`)")
    ws = tmp_path_factory.mktemp("colcon_ws")
    _copy_source(ws / "src" / PACKAGE)
    result = subprocess.run(
        [str(colcon), "build", "--base-paths", "src", "--event-handlers", "console_direct+"],
        cwd=ws,
        env=_build_env(ws),
        capture_output=True,
        text=True,
        timeout=600,
    )
    if result.returncode != 0:
        pytest.fail(f"colcon build failed (rc={result.returncode}):\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}")
    return ws


def _sourced(workspace: Path, command: str) -> subprocess.CompletedProcess[str]:
    """Run ``command`` in bash after ``source install/setup.bash``, as a ROS user would."""
    env = dict(os.environ)
    for name in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH"):
        env.pop(name, None)
    # The ROS wheels live in the venv; a ROS user would have sourced /opt/ros/jazzy first.
    env["AMENT_PREFIX_PATH"] = sys.prefix
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    setup = workspace / "install" / "setup.bash"
    return subprocess.run(
        ["bash", "-c", f"source {shlex.quote(str(setup))} && {command}"],
        cwd=workspace,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_install_layout(workspace: Path) -> None:
    prefix = workspace / "install" / PACKAGE
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    assert (prefix / "share" / PACKAGE / "config").is_dir()
    assert (prefix / "share" / PACKAGE / "config" / "demo.yaml").is_file()
    for name in ("lifter.launch.py", "demo.launch.py"):
        assert (prefix / "share" / PACKAGE / "launch" / name).is_file(), name
    assert (prefix / "share" / PACKAGE / "rviz" / "rumpl.rviz").is_file()
    assert (prefix / "lib" / PACKAGE / "lifter_node").is_file()
    assert (prefix / "lib" / PACKAGE / "rumpl").is_file()
    assert (workspace / "install" / "setup.bash").is_file()


def test_installed_lifter_node_help(workspace: Path) -> None:
    executable = workspace / "install" / PACKAGE / "lib" / PACKAGE / "lifter_node"
    result = _sourced(workspace, f"{shlex.quote(str(executable))} --help")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "usage: lifter_node" in result.stdout


RESOLVE_SCRIPT = textwrap.dedent(
    """
    import json
    import rumpl_ros
    from ament_index_python.packages import get_package_share_directory
    from rumpl_ros.resources import share_directory

    print(json.dumps({
        "ament_share": get_package_share_directory("rumpl_ros"),
        "resources_share": str(share_directory()),
        "module": rumpl_ros.__file__,
    }))
    """
)


def test_share_directory_resolves_to_install(workspace: Path) -> None:
    result = _sourced(workspace, f"python -c {shlex.quote(RESOLVE_SCRIPT)}")
    assert result.returncode == 0, result.stdout + result.stderr
    found = json.loads(result.stdout.strip().splitlines()[-1])
    prefix = (workspace / "install" / PACKAGE).resolve()
    share = prefix / "share" / PACKAGE

    assert Path(found["ament_share"]).resolve() == share
    assert Path(found["resources_share"]).resolve() == share
    # The installed copy is imported, not the editable checkout.
    assert Path(found["module"]).resolve().is_relative_to(prefix)
    assert (share / "package.xml").is_file()
    assert (share / "config").is_dir()
