"""The shipped example parameter file runs as the README writes it, with only what ``make install``
installs: ``lifter_node --ros-args --params-file <share>/config/lifter.yaml`` from another folder
starts (every camera in a format whose messages come from PyPI), and a SIGTERM ends it with status 0.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from rumpl_ros.node_settings import params_file_values
from rumpl_ros.resources import share_directory

#: The node's log line once it is built, before it spins.
READY = "publishing skeletons on"


def test_shipped_example_uses_formats_installable_from_pypi() -> None:
    flat = params_file_values(share_directory() / "config" / "lifter.yaml")
    formats = {flat.get(f"{cam}.format", "yolo") for cam in flat["cameras"]}
    assert formats == {"keypoints_cloud"}, formats
    text = (share_directory() / "config" / "lifter.yaml").read_text(encoding="utf-8")
    assert "#   format: yolo" in text  # the commented yolo_ros camera


def test_shipped_example_starts_from_another_folder(tmp_path: Path) -> None:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # no built yolo_msgs / hri_msgs: only the PyPI packages
    params = share_directory() / "config" / "lifter.yaml"
    proc = subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.lifter_node", "--ros-args", "--params-file",
                             str(params)], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if READY in line:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        up = ready.wait(timeout=90.0)
        out = "".join(lines)
        assert up, f"the node did not start (rc {proc.poll()}):\n{out}"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(timeout=5.0)
    out = "".join(lines)
    assert "yolo_msgs" not in out and "Traceback" not in out, out
    assert "cam_front" in out and "keypoints_cloud" in out, out
    # tf.publish_cameras is on in the example; without tf2_msgs (not on PyPI) it is one warning, not a stop
    assert "tf.publish_cameras: tf2_msgs is not importable" in out, out
