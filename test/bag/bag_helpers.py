"""Helpers of the bag tests: a small known motion (no mocap files needed) and small synthetic bags."""

from __future__ import annotations

from pathlib import Path

from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene, write_scene_bag
from rumpl_ros.synth.motion import Motion


def known_motion(frames: int, fps: float = 30.0) -> Motion:
    """The package's procedural motion (no mocap files needed)."""
    return builtin_motion(frames, fps)


def make_bag(path: Path, fmt: str = "keypoints_cloud", *, frames: int = 40, cameras: int = 3, seed: int = 0,
             dropouts: tuple = ()) -> Path:
    cfg = SyntheticBagConfig(frames=frames, cameras=cameras, seed=seed, dropouts=dropouts)
    write_scene_bag(synthesize_scene(cfg, motions=[known_motion(frames + 5)]), path, fmt)
    return path
