"""Seeded lifter inputs covering the runtime's paths, for the reference-equality test.

``cases()`` builds the same batches every time (fixed seeds). The reference outputs
in ``data/lifter_reference.npz`` were computed from these batches by the runtime
before its speed rework (commit 045dd5e) with the model shipped then, kept as
``data/lifter_reference_model.ts``; ``test_lifter_reference.py`` checks that the
current runtime still produces them. Regenerate only for an intended change of
results: ``python test/model/lifter_cases.py`` (with that model).

The batches mix: plumb_bob, rational_polynomial, equidistant and zero distortion,
skewed intrinsics, 1 to 8 views, cameras shared between persons and equal copies,
NaN pixels, zero / NaN / low confidences, outlier views, pixels beyond the lens
model's range, a person with no observation at all, and a person behind a camera.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model.runtime import PersonViews

REFERENCE_FILE = Path(__file__).parent / "data" / "lifter_reference.npz"
#: The model ``REFERENCE_FILE``'s lifts were computed with (the default model of commit 045dd5e).
REFERENCE_MODEL = Path(__file__).parent / "data" / "lifter_reference_model.ts"

_DISTORTIONS: tuple[tuple[str, np.ndarray], ...] = (
    ("plumb_bob", np.array([-0.12, 0.03, 0.001, -0.0005, 0.0])),
    ("plumb_bob", np.zeros(5)),
    ("rational_polynomial", np.array([0.3, -0.05, 0.0008, 0.0003, 0.001, 0.6, -0.02, 0.004])),
    ("equidistant", np.array([0.05, -0.01, 0.002, -0.0005])),
    ("plumb_bob", np.array([-0.3, 0.1, 0.0, 0.0, -0.02])),
)


def rig(n: int, seed: int) -> list[Camera]:
    """``n`` cameras on a ring around the origin (world metres), each with its own intrinsics and distortion."""
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(n):
        model, D = _DISTORTIONS[(i + seed) % len(_DISTORTIONS)]
        f = rng.uniform(600, 1800)
        w, h = (1920, 1080) if i % 2 else (1280, 720)
        skew = 0.5 if i % 3 == 2 else 0.0
        K = np.array([[f, skew, w / 2 + rng.normal(0, 5)], [0, f * rng.uniform(0.98, 1.02), h / 2], [0, 0, 1]])
        az = 2 * np.pi * i / n + rng.uniform(-0.3, 0.3)
        eye = np.array([rng.uniform(3, 6) * np.cos(az), rng.uniform(3, 6) * np.sin(az), rng.uniform(1.0, 3.0)])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.2, 3), roll_rad=rng.normal(0, 0.05))
        cams.append(Camera(f"cam{i}", K, D, (w, h), R=R, t=-R @ eye, distortion_model=model))
    return cams


def _person(cams: list[Camera], rng: np.random.Generator, kind: str) -> PersonViews:
    """One person (17 COCO joints around 1 m height) seen by ``cams``, damaged according to ``kind``."""
    v = len(cams)
    joints = rng.normal(0, 0.3, (17, 3)) + np.array([rng.normal(0, 0.5), rng.normal(0, 0.5), 1.0])
    px = np.stack([project_points_world(c, joints)[0] for c in cams]) + rng.normal(0, 3.0, (v, 17, 2))
    conf = rng.uniform(0.35, 1.0, (v, 17))
    if kind == "damaged":
        px[rng.random((v, 17)) < 0.1] = np.nan
        conf[rng.random((v, 17)) < 0.1] = 0.0
        conf[rng.random((v, 17)) < 0.1] = rng.uniform(0.0, 0.3)
        if v >= 3:
            px[0, :6] += rng.normal(0, 150, (6, 2))  # outlier view for the head joints
        conf[:, 4] = 0.0  # right ear unseen
        if v >= 2:
            conf[1:, 9] = 0.0  # left wrist in one view only
        px[v - 1, 12] = (1e6, -1e6)  # far beyond the lens model's range
    elif kind == "nan_conf":
        conf[rng.random((v, 17)) < 0.2] = np.nan
    elif kind == "unseen":
        conf[:] = 0.0
    elif kind == "all_nan":
        px[:] = np.nan
    return PersonViews(cams, px, conf)


def cases() -> list[list[PersonViews]]:
    """The seeded batches (each a list of persons for one ``Lifter.lift`` call)."""
    rng = np.random.default_rng(2026)
    out: list[list[PersonViews]] = []
    for v in (1, 2, 3, 4, 5, 8):
        cams = rig(v, seed=v)
        out.append([_person(cams, rng, "clean")])
        out.append([_person(cams, rng, "damaged")])
    big = rig(8, seed=11)
    copies = [c.with_pose(c.R, c.t) for c in big]  # equal values, other objects
    batch = [
        _person(big[:4], rng, "clean"),
        _person(big[2:7], rng, "damaged"),
        _person(copies[:3], rng, "nan_conf"),
        _person(big[:2], rng, "unseen"),
        _person(big, rng, "damaged"),
        _person(big[5:6], rng, "clean"),
        _person(copies[1:5], rng, "all_nan"),
        _person([big[3], big[0], big[6]], rng, "clean"),
    ]
    out.append(batch)
    same = rig(4, seed=21)
    out.append([_person(same, rng, kind) for kind in ("clean", "damaged", "clean", "nan_conf", "clean", "damaged")])
    # A person partly behind a camera: joints on both sides of camera 0's image plane.
    behind = rig(3, seed=31)
    p = _person(behind, rng, "clean")
    c0 = behind[0]
    pts = np.stack([c0.centre_world + (k - 8) * 0.05 * c0.R[2] for k in range(17)])
    px = np.array(p.pixels)
    for i, cam in enumerate(behind):
        px[i] = project_points_world(cam, pts)[0]
    out.append([PersonViews(behind, px, np.array(p.confidence))])
    return out


def lift_outputs(lifter: object, batches: list[list[PersonViews]]) -> dict[str, np.ndarray]:
    """Every ``LiftResult`` field of every batch, keyed ``"<batch>_<field>"`` (fields that are None left out)."""
    out: dict[str, np.ndarray] = {}
    for k, persons in enumerate(batches):
        res = lifter.lift(persons)  # type: ignore[attr-defined]
        for name, value in res._asdict().items():
            if value is not None:
                out[f"{k}_{name}"] = np.asarray(value)
    return out


def input_outputs(batches: list[list[PersonViews]]) -> dict[str, np.ndarray]:
    """Every ``LifterInputs`` field (``build_inputs(*views_to_arrays(...))``), keyed ``"<batch>_inp_<field>"``."""
    from rumpl_ros.model.features import build_inputs
    from rumpl_ros.model.runtime import views_to_arrays

    out: dict[str, np.ndarray] = {}
    for k, persons in enumerate(batches):
        inp = build_inputs(*views_to_arrays(persons))
        for name, value in inp._asdict().items():
            out[f"{k}_inp_{name}"] = np.asarray(value)
    return out


def main() -> int:
    """Write ``REFERENCE_FILE`` from the current runtime and ``REFERENCE_MODEL``."""
    from rumpl_ros.model.runtime import Lifter

    lifter = Lifter(REFERENCE_MODEL, threads=1)
    REFERENCE_FILE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE_FILE, **lift_outputs(lifter, cases()), **input_outputs(cases()))
    print(f"wrote {REFERENCE_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
