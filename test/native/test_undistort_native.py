"""The native undistortion kernel (``rumpl_ros/native/undistort.c``) == the numpy / OpenCV reference.

``preprocessing.select("native").normalize`` (the kernel) against the reference
``pixels_to_normalized_many`` on seeded random cameras: plumb_bob (k1..k3, p1, p2), rational_polynomial
(k4..k6), skew, zero distortion, mixed batches with equidistant cameras; pixels inside,
on the edge of and far outside the image, NaN / inf pixels, strong barrel distortion
beyond the fold (NaN). Finite results agree to 1e-10 (they are in fact bit-identical:
the kernel reproduces OpenCV's iteration and the Newton polish operation by operation)
and NaN exactly where the reference gives NaN. End to end, the shipped lifter gives the
same joints from the kernels' preprocessing as from the references'. Fails without the
kernel unless ``RUMPL_ALLOW_NO_NATIVE=1``.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world, projection
from rumpl_ros.geometry.projection import CameraBatch, pixels_to_normalized, pixels_to_normalized_many
from rumpl_ros.model import preprocessing
from rumpl_ros.model.runtime import Lifter, PersonViews
from rumpl_ros.native import undistort

from . import scenes

W, H = 1280, 720
TOL = 1e-10  # normalised units (the kernel is bit-identical on these cases; this is the promise)


@pytest.fixture(autouse=True)
def _require_kernel() -> None:
    if not undistort.available():
        message = f"native undistortion kernel unavailable: {undistort.unavailable_reason()}"
        if os.environ.get("RUMPL_ALLOW_NO_NATIVE") == "1":
            pytest.skip(message)
        pytest.fail(message + " (build it with pip install -e .; RUMPL_ALLOW_NO_NATIVE=1 skips)")


def _camera(rng: np.random.Generator, model: str, i: int, strength: float = 1.0, skew: float = 0.0) -> Camera:
    f = rng.uniform(500, 1500)
    K = np.array(
        [[f, skew, W / 2 + rng.normal(0, 10)], [0, f * rng.uniform(0.95, 1.05), H / 2 + rng.normal(0, 10)], [0, 0, 1]]
    )
    if model == "pinhole":
        return Camera(f"c{i}", K, np.zeros(5) if i % 2 else [], (W, H))
    if model == "equidistant":
        return Camera(f"c{i}", K, rng.normal(0, 0.05, 4), (W, H), distortion_model="equidistant")
    D = np.array(
        [rng.normal(0, 0.2), rng.normal(0, 0.05), rng.normal(0, 0.004), rng.normal(0, 0.004), rng.normal(0, 0.02)]
    )
    D *= strength
    if model == "rational":
        D = np.concatenate([D, rng.normal(0, 0.15, 3) * strength])
        return Camera(f"c{i}", K, D, (W, H), distortion_model="rational_polynomial")
    return Camera(f"c{i}", K, D, (W, H))


def _pixels(rng: np.random.Generator, c: int) -> np.ndarray:
    """(C, M, 2): inside, on the edges and corners, far outside, NaN and inf pixels."""
    inside = rng.uniform(0, 1, (c, 120, 2)) * [W - 1, H - 1]
    edges = np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1], [-0.5, H / 2], [W - 0.5, H / 2], [W / 2, -0.5]])
    far = rng.uniform(-6, 7, (c, 40, 2)) * [W, H]
    bad = np.array([[np.nan, 100.0], [100.0, np.nan], [np.nan, np.nan], [np.inf, 10.0], [10.0, -np.inf]])
    px = np.concatenate(
        [inside, np.broadcast_to(edges, (c, *edges.shape)), far, np.broadcast_to(bad, (c, *bad.shape))], 1
    )
    return np.ascontiguousarray(px)


def _both(monkeypatch: pytest.MonkeyPatch, batch: CameraBatch, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kernel, reference) results: ``select("native").normalize`` and ``pixels_to_normalized_many``."""
    return preprocessing.select("native").normalize(batch, px), pixels_to_normalized_many(batch, px)


@pytest.fixture
def kernel_calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[object, ...]]:
    """A list that gets the arguments of each call of the undistortion kernel (which still runs)."""
    calls: list[tuple[object, ...]] = []
    real = preprocessing._UNDISTORT_MANY

    def spy(*args: object) -> int:
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(preprocessing, "_UNDISTORT_MANY", spy)
    return calls


def _assert_same(got: np.ndarray, ref: np.ndarray) -> float:
    assert got.shape == ref.shape and got.dtype == np.float64
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(ref))
    fin = np.isfinite(ref)
    diff = float(np.abs(got[fin] - ref[fin]).max(initial=0.0))
    assert diff <= TOL
    return diff


def test_who_calls_the_kernel(kernel_calls: list[tuple[object, ...]]) -> None:
    """select("native").normalize runs the kernel once per call (equidistant rows on OpenCV), the reference never;
    empty pixels and a Sequence of cameras are handled as by the reference."""
    rng = np.random.default_rng(0)
    cams = [_camera(rng, "plumb_bob", 0), _camera(rng, "equidistant", 1), _camera(rng, "rational", 2)]
    batch = CameraBatch(cams)
    px = _pixels(rng, 3)
    normalize = preprocessing.select("native").normalize
    got = normalize(batch, px)
    assert len(kernel_calls) == 1
    np.testing.assert_array_equal(got[1], pixels_to_normalized(cams[1], px[1]))  # the camera left to OpenCV
    np.testing.assert_array_equal(normalize(cams, px), got)  # a list of cameras: its own CameraBatch
    assert len(kernel_calls) == 2
    pixels_to_normalized_many(batch, px)
    preprocessing.select("numpy").normalize(batch, px)
    assert normalize(batch, np.zeros((3, 0, 2))).shape == (3, 0, 2)
    assert len(kernel_calls) == 2
    normalize(batch, px.tolist())  # any array-like, as the reference
    assert len(kernel_calls) == 3


def test_camera_params_are_cached_per_batch() -> None:
    """The kernel's per-camera constants are built once per CameraBatch and match the cameras."""
    rng = np.random.default_rng(1)
    cams = [_camera(rng, m, i) for i, m in enumerate(["pinhole", "plumb_bob", "rational", "equidistant"])]
    batch = CameraBatch(cams)
    params = undistort.camera_params(cams, projection.UNDISTORT_TOL_PX)
    assert not params.flags.writeable
    np.testing.assert_array_equal(
        params[:, 0], [undistort.KIND_PINHOLE, undistort.KIND_PLUMB_BOB, undistort.KIND_RATIONAL, undistort.KIND_SKIP]
    )
    np.testing.assert_array_equal(params[:, 1:6], batch.intrinsics[..., 0])
    np.testing.assert_array_equal(params[2, 7:15], cams[2].D)
    np.testing.assert_array_equal(params[1, 7:15], np.pad(cams[1].D, (0, 3)))
    addr = preprocessing._batch_params(batch)
    assert preprocessing._batch_params(batch) == addr
    held, cached, _ = preprocessing._PARAMS[id(batch)]
    assert held is batch
    np.testing.assert_array_equal(cached, params)


@pytest.mark.parametrize("model", ["plumb_bob", "rational", "pinhole"])
@pytest.mark.parametrize("strength", [0.3, 1.0, 3.0])
def test_single_model_batches(monkeypatch: pytest.MonkeyPatch, model: str, strength: float) -> None:
    rng = np.random.default_rng(hash((model, strength)) % 2**32)
    for _ in range(5):
        cams = [_camera(rng, model, i, strength, skew=float(rng.choice([0.0, rng.normal(0, 3)]))) for i in range(4)]
        batch = CameraBatch(cams)
        px = _pixels(rng, len(cams))
        got, ref = _both(monkeypatch, batch, px)
        _assert_same(got, ref)
        assert np.isnan(got[:, -5:]).all()  # NaN / inf pixels
        # and the same as the per-camera function
        for i, cam in enumerate(cams):
            _assert_same(got[i], pixels_to_normalized(cam, px[i]))


def test_mixed_batches_with_equidistant(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(11)
    models = ["plumb_bob", "rational", "pinhole", "equidistant"]
    for trial in range(30):
        chosen = [models[trial % 4], *rng.choice(models, size=int(rng.integers(1, 6)))]
        cams = [
            _camera(rng, m, i, float(rng.choice([0.3, 1.0, 3.0])), skew=float(rng.normal(0, 2)))
            for i, m in enumerate(chosen)
        ]
        batch = CameraBatch(cams)
        assert batch.equidistant == tuple(i for i, m in enumerate(chosen) if m == "equidistant")
        px = _pixels(rng, len(cams)).reshape(len(cams), 2, -1, 2)  # any leading shape
        got, ref = _both(monkeypatch, batch, px)
        _assert_same(got, ref)


def test_strong_barrel_beyond_the_fold(monkeypatch: pytest.MonkeyPatch) -> None:
    """k1 = -0.5: the distortion folds over at r = 0.816 (distorted radius 0.544); pixels beyond are NaN."""
    K = np.array([[800.0, 0, 640], [0, 800.0, 360], [0, 0, 1]])
    cams = [
        Camera("barrel", K, [-0.5, 0, 0, 0, 0], (W, H)),
        Camera("barrel_t", K, [-0.5, 0.02, 0.001, -0.002, 0.0], (W, H)),
        Camera(
            "barrel_r", K, [-0.5, 0.0, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0], (W, H), distortion_model="rational_polynomial"
        ),
    ]
    batch = CameraBatch(cams)
    radius = np.linspace(0, 2.0, 401)  # distorted normalised radius
    ang = np.linspace(0, 2 * np.pi, 7)[:, None]
    px = np.stack([640 + 800 * radius * np.cos(ang), 360 + 800 * radius * np.sin(ang)], -1).reshape(-1, 2)
    px = np.ascontiguousarray(np.broadcast_to(px, (3, *px.shape)))
    got, ref = _both(monkeypatch, batch, px)
    _assert_same(got, ref)
    r = np.broadcast_to(np.tile(radius, 7), got.shape[:2])
    assert np.isfinite(got[0][r[0] < 0.5]).all()
    assert np.isnan(got[0][r[0] > 0.56]).all()  # beyond the fold: no solution
    assert np.isnan(got).any(axis=-1).sum() > 1000
    # the Newton polish ran, and rescued some points and not others
    out, polished = undistort.undistort_many(undistort.camera_params(cams, projection.UNDISTORT_TOL_PX), px)
    assert polished > 0
    np.testing.assert_array_equal(out, got)


def test_newton_polish_rescues_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """Points where OpenCV's iteration fails the check but Newton finds the solution (finite after the polish)."""
    rng = np.random.default_rng(3)
    rescued = failed = 0
    for _ in range(20):
        cams = [_camera(rng, m, i, 3.0) for i, m in enumerate(["plumb_bob", "rational"] * 2)]
        batch = CameraBatch(cams)
        px = _pixels(rng, 4)
        got, ref = _both(monkeypatch, batch, px)
        _assert_same(got, ref)
        for i, cam in enumerate(cams):
            y = (px[i, :-5, 1] - cam.K[1, 2]) / cam.K[1, 1]  # the distorted normalised targets
            t = np.stack([(px[i, :-5, 0] - cam.K[0, 2] - cam.K[0, 1] * y) / cam.K[0, 0], y], -1)
            est = undistort.opencv_fixed_point(np.pad(cam.D, (0, 8 - cam.D.size)), t)
            with np.errstate(invalid="ignore", over="ignore"):
                fails = ~(
                    np.abs(projection.distort_normalized(cam, est) - t).max(-1)
                    < projection.UNDISTORT_TOL_PX / max(cam.K[0, 0], cam.K[1, 1])
                )
            rescued += int((fails & np.isfinite(got[i, :-5, 0])).sum())
            failed += int((fails & np.isnan(got[i, :-5, 0])).sum())
    assert rescued > 0 and failed > 0


def test_fixed_point_is_opencvs(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel's copy of cv2.undistortPoints' iteration gives OpenCV's values bit for bit."""
    rng = np.random.default_rng(7)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    for trial in range(60):
        D = np.concatenate([rng.normal(0, 0.2, 2), rng.normal(0, 0.01, 2), rng.normal(0, 0.1, 1)])
        if trial % 2:
            D = np.concatenate([D, rng.normal(0, 0.2, 3)])
        t = rng.uniform(-1.5, 1.5, (200, 2))
        ref = cv2.undistortPoints(t.reshape(-1, 1, 2), np.eye(3), D, criteria=criteria).reshape(-1, 2)
        np.testing.assert_array_equal(undistort.opencv_fixed_point(D, t), ref)


def test_empty_and_shapes(monkeypatch: pytest.MonkeyPatch) -> None:
    cams = [_camera(np.random.default_rng(1), "plumb_bob", 0), _camera(np.random.default_rng(2), "equidistant", 1)]
    batch = CameraBatch(cams)
    assert pixels_to_normalized_many(batch, np.zeros((2, 0, 2))).shape == (2, 0, 2)
    with pytest.raises(ValueError):
        pixels_to_normalized_many(batch, np.zeros((3, 5, 2)))
    px = np.asfortranarray(np.random.default_rng(3).uniform(0, 700, (2, 6, 2)))  # not C-contiguous
    ro = np.ascontiguousarray(px)
    ro.setflags(write=False)  # read-only input
    for arr in (px, ro, px.astype(np.float32)):
        got, ref = _both(monkeypatch, batch, arr)
        _assert_same(got, ref)
    assert pixels_to_normalized_many(CameraBatch([]), np.zeros((0, 3, 2))).shape == (0, 3, 2)


# --- end to end ----------------------------------------------------------------------------------


def _rig(n: int, rng: np.random.Generator) -> list[Camera]:
    cams = []
    models = ["plumb_bob", "rational_polynomial", "plumb_bob", "equidistant", "plumb_bob", "plumb_bob"]
    for i in range(n):
        f = rng.uniform(800, 1600)
        K = np.array([[f, rng.choice([0.0, 1.5]), 960 + rng.normal(0, 5)], [0, f, 540 + rng.normal(0, 5)], [0, 0, 1]])
        az = 2 * np.pi * i / n + rng.uniform(-0.2, 0.2)
        eye = np.array([4.5 * np.cos(az), 4.5 * np.sin(az), rng.uniform(1.5, 2.8)])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
        model = models[i % len(models)]
        D = {
            "plumb_bob": [-0.25, 0.08, 0.0005, -0.0003, -0.01] if i % 3 else [0.0] * 5,
            "rational_polynomial": [0.3, -0.1, 0.001, 0.0004, 0.01, 0.5, -0.05, 0.01],
            "equidistant": [0.02, -0.01, 0.003, -0.001],
        }[model]
        cams.append(Camera(f"cam{i}", K, D, (1920, 1080), R=R, t=-R @ eye, distortion_model=model))
    return cams


def _person(cams: list[Camera], rng: np.random.Generator, damaged: bool) -> PersonViews:
    v = len(cams)
    joints = rng.normal(0, 0.3, (17, 3)) + np.array([rng.normal(0, 0.4), rng.normal(0, 0.4), 1.0])
    px = np.stack([project_points_world(c, joints)[0] for c in cams]) + rng.normal(0, 2.0, (v, 17, 2))
    conf = rng.uniform(0.35, 1.0, (v, 17))
    if damaged:
        px[rng.random((v, 17)) < 0.1] = np.nan
        px[0, :3] = [[-9000.0, 100.0], [20000.0, -30000.0], [1e6, 1e6]]  # far outside the image
    return PersonViews(cams, px, conf)


@pytest.fixture(scope="module")
def lifter() -> Lifter:
    return Lifter(threads=1)


def test_lifter_same_with_and_without_kernel(
    lifter: Lifter, kernel_calls: list[tuple[object, ...]], lift_prep_calls: list[int]
) -> None:
    """The lifter's joints from the kernels' preprocessing == from the references' (distortion models mixed)."""
    rng = np.random.default_rng(2031)
    cams = _rig(6, rng)
    batches = [
        [_person(cams[:4], rng, False)],
        [_person(cams[:4], rng, True), _person(cams[2:6], rng, True), _person(cams, rng, False)],
        [_person(cams[i : i + 2], rng, i % 2 == 0) for i in range(5)],
    ]
    native, reference = preprocessing.select("native"), preprocessing.select("numpy")
    for persons in batches:
        n = len(kernel_calls)
        arrays = scenes.rays_from_views(persons, native.normalize)
        assert len(kernel_calls) > n, "the undistortion kernel did not run"
        ref_arrays = scenes.rays_from_views(persons, reference.normalize)
        for a, b in zip(arrays, ref_arrays, strict=True):  # the undistortion is bit-identical
            np.testing.assert_array_equal(a, b)
        n = len(lift_prep_calls)
        inp = native.build_inputs(*arrays)
        assert len(lift_prep_calls) == n + 1
        got = lifter.lift_inputs(inp)
        want_inp = reference.build_inputs(*ref_arrays)
        want = lifter.lift_inputs(want_inp)
        assert len(lift_prep_calls) == n + 1
        np.testing.assert_array_equal(inp.observed, want_inp.observed)
        np.testing.assert_allclose(got, want, atol=1e-6, rtol=0, equal_nan=True)
        np.testing.assert_allclose(
            inp.triangulated_world, want_inp.triangulated_world, atol=1e-9, rtol=1e-9, equal_nan=True
        )
