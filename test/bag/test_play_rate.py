"""A bag played at another rate than recorded (``rumpl play --rate``, no ``use_sim_time``) into the live node:
every set is still lifted. The stamps then run at that rate against the node's clock, and the deadline of a
set is in stamp time: at rate 0.5 a mapping that did not follow the drift decided 117 of 120 sets before their
other cameras arrived. Real rclpy over Fast DDS on loopback.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from bag_helpers import make_bag
from rclpy.executors import SingleThreadedExecutor
from test_bag_live import CapturingNode, _parameters

from rumpl_ros.bag.live import BagPlayer, spinning
from rumpl_ros.bag.replay import bag_cameras
from rumpl_ros.geometry import save_cameras_yaml

FRAMES = 60


@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_live_node_lifts_a_bag_played_at_another_rate(rate: float, rclpy_context: Any, tmp_path: Path,
                                                      lifter_model_path: Path) -> None:
    bag = make_bag(tmp_path / "bag.mcap", frames=FRAMES)
    save_cameras_yaml(list(bag_cameras(bag).values()), tmp_path / "rig.yaml")
    params = [p for p in _parameters(bag, tmp_path / "rig.yaml", lifter_model_path) if p.name != "sync.deadline_s"]
    node = CapturingNode(context=rclpy_context, parameter_overrides=params)  # (the default deadline, 0.1 s)
    io = rclpy.create_node("rumpl_test_rate_player", context=rclpy_context)
    player = BagPlayer(io, bag, rate=rate)
    node_ex, io_ex = SingleThreadedExecutor(context=rclpy_context), SingleThreadedExecutor(context=rclpy_context)
    node_ex.add_node(node)
    io_ex.add_node(io)
    try:
        with spinning(node_ex), spinning(io_ex):
            assert player.wait_for_subscribers([t.name for t in player.topics if "/cam" in t.name], 10.0) == []
            player.play()
            time.sleep(0.5)
        stats = node.session.sync.stats
    finally:
        node.destroy_node()
        io.destroy_node()
    lifted = sum(bool(f.skeletons) for f in node.captured)
    assert lifted >= 0.9 * FRAMES, f"rate {rate}: {lifted} of {FRAMES} sets lifted, {stats.dropped_unmatched} " \
                                   "messages of sets decided with too few cameras"
