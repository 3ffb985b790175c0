"""The C kernel (``rumpl_ros.native``) gives what the numpy reference ``features.build_inputs`` gives.

Every ``LifterInputs`` field of ``preprocessing.select("native").build_inputs`` (the kernel,
``triangulator=None``) against the reference on the same arrays: bool fields exactly, float64
fields within 1e-9 (relative and absolute), float32 fields within 1e-6, NaN patterns
exactly. Seeded scenes cover B = 1 and B > 1 with different view counts per person
(padded views), 1 to 9 views, 1 to 30 joints, NaN points, zero / low / threshold / NaN
confidences, joints seen by 0, 1, 2 and 3+ usable views, persons without a triangulated
joint (the numpy single-view centre), persons without any ray, points behind cameras,
nearly parallel rays (the Gram solve's det threshold), outlier views and the inlier
re-selection branch, huge coordinates (non-finite Gram entries), non-finite ray
directions, and random geometry. The branches are checked to be taken (spies on the
numpy code), so the comparisons cannot pass vacuously.
"""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros import native
from rumpl_ros.geometry import triangulation
from rumpl_ros.model import preprocessing
from rumpl_ros.model.features import LifterInputs, build_inputs, default_triangulator

from . import scenes

F64_TOL = 1e-9
F32_TOL = 1e-6


def numpy_inputs(arrays: scenes.Scene, monkeypatch: pytest.MonkeyPatch | None = None) -> LifterInputs:
    """The reference ``features.build_inputs`` (numpy only: it never calls the kernel)."""
    return build_inputs(*arrays)


def native_inputs(arrays: scenes.Scene) -> LifterInputs:
    """``select("native").build_inputs`` (asserting that the kernel ran, not the reference)."""
    out = preprocessing._kernel_inputs(*arrays[:6])
    assert out is not None, "the kernel declined the arrays"
    via_select = preprocessing.select("native").build_inputs(*arrays)
    for name, a, b in zip(out._fields, out, via_select, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=f"{name}: select('native') did not take the kernel")
    return out


def assert_same(got: LifterInputs, want: LifterInputs, scale: float = 1.0) -> None:
    """Equal fields: bool exactly, NaN patterns exactly, floats within ``scale`` times the tolerances."""
    for name, a, b in zip(got._fields, got, want, strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype, (name, a.shape, a.dtype, b.shape, b.dtype)
        if a.dtype == bool:
            np.testing.assert_array_equal(a, b, err_msg=name)
            continue
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{name}: NaN pattern")
        tol = (F32_TOL if a.dtype == np.float32 else F64_TOL) * scale
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol, equal_nan=True, err_msg=name)


def check(arrays: scenes.Scene, monkeypatch: pytest.MonkeyPatch) -> LifterInputs:
    """Kernel == numpy on ``arrays``; returns the numpy result."""
    want = numpy_inputs(arrays, monkeypatch)
    assert_same(native_inputs(arrays), want)
    return want


@pytest.mark.parametrize("seed", range(12))
def test_random_batches(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(seed)
    b = [1, 1, 2, 3, 5, 8][seed % 6]
    views = [int(n) for n in rng.integers(1, 10, size=b)]
    j = [17, 17, 1, 5, 30, 17][seed % 6]
    want = check(scenes.scene(rng, views, j, damage=0.1, outliers=0.1), monkeypatch)
    if b > 1 and min(views) < max(views):  # padded views: no rays
        assert not want.token_mask[int(np.argmin(views)), max(views) - 1].any()


@pytest.mark.parametrize("seed", range(8))
def test_random_geometry(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Random poses, points and confidences: most points behind some camera, confidences at the threshold."""
    rng = np.random.default_rng(100 + seed)
    arrays = scenes.garbage(rng, b=1 + seed % 3, v=1 + seed % 7, j=17)
    want = check(arrays, monkeypatch)
    assert want.init_state[..., 1].any()  # single-ray guesses happen here


@pytest.mark.parametrize("v", [1, 2, 3, 4, 8, 9])
def test_clean_persons_every_view_count(v: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(200 + v)
    want = check(scenes.scene(rng, [v, v, v]), monkeypatch)
    valid = want.init_state[..., 0] > 0
    assert valid.all() == (v >= 2)


def test_joints_seen_by_0_1_2_and_more_views(monkeypatch: pytest.MonkeyPatch) -> None:
    """Joint k is usable in min(k, 5) views (k = 0..5), each also with a NaN point and a low confidence elsewhere."""
    rng = np.random.default_rng(7)
    R, C = scenes.ring(6, rng)
    xy, conf = scenes.person(R, C, rng, 18)
    for k in range(18):
        seen = k % 6
        conf[seen:, k] = 0.0
        if seen < 6:
            conf[seen, k] = 0.2  # observed, below the threshold: a ray, not in the triangulation
    xy[0, 5] = np.nan
    arrays = scenes.assemble([R], [C], [xy], [conf], 6)
    want = check(arrays, monkeypatch)
    usable = ((np.where(arrays[3], arrays[2], 0.0) >= 0.3) & np.isfinite(arrays[4]).all(-1))[0].sum(axis=0)
    tri = want.init_state[0, :, 0] > 0
    np.testing.assert_array_equal(tri, usable >= 2)
    assert set(usable.tolist()) >= {0, 1, 2, 3, 4, 5}
    assert (want.init_state[0, :, 1] > 0).any()  # single-ray guesses for the joints with one usable view


def test_persons_without_a_triangulated_joint_or_any_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """The single-view centre (numpy, called by the kernel's wrapper) and the empty person (centre 0)."""
    rng = np.random.default_rng(8)
    arrays = list(scenes.scene(rng, [4, 1, 3, 2]))
    mask, conf = arrays[3], arrays[2]
    conf[2, 1:] = np.where(mask[2, 1:], 0.1, 0.0)  # person 2: only view 0 usable -> nothing triangulated
    mask[3] = False  # person 3: no ray at all
    conf[3] = 0.0
    arrays[4][3] = np.nan
    arrays[0][3] = 0.0
    arrays = tuple(arrays)
    want = check(arrays, monkeypatch)
    assert not want.init_state[1:3, :, 0].any() and want.init_state[0, :, 0].all()
    np.testing.assert_array_equal(want.centre_world[3], 0.0)
    assert not want.observed[3].any()
    prep = native.lift_prep(
        *arrays[:6], conf_threshold=0.3, reproj_threshold_m=0.1, min_views=2, position_scale_m=4.0,
        offset_scale_m=0.02, centre_fallback=lambda persons: np.full((len(persons), 3), np.nan),
    )  # fmt: skip
    assert prep is not None
    np.testing.assert_array_equal(prep.needs_centre, [False, True, True, True])
    np.testing.assert_array_equal(prep.centre_world[1:], 0.0)  # NaN centres become 0 (np.nan_to_num)


def test_points_behind_cameras(monkeypatch: pytest.MonkeyPatch) -> None:
    """Joints on both sides of camera 0's image plane; behind it, the 4-view joints drop view 0 (an outlier),
    the joints seen by views 0 and 1 only are invalid (cheirality)."""
    rng = np.random.default_rng(9)
    R, C = scenes.ring(4, rng)
    pts = C[0] + np.outer(np.arange(17) - 8.0, R[0, 2]) * 0.1 + rng.normal(0, 0.05, (17, 3))
    cam = np.einsum("vij,vpj->vpi", R, pts[None] - C[:, None])
    xy = cam[..., :2] / cam[..., 2:3]  # behind a camera: the mirrored point
    conf = rng.uniform(0.4, 1.0, (4, 17))
    conf[2:, ::2] = 0.0  # even joints: views 0 and 1 only
    arrays = scenes.assemble([R], [C], [xy], [conf], 4)
    want = check(arrays, monkeypatch)
    tri = want.init_state[0, :, 0] > 0
    behind = np.arange(17) < 8
    assert tri[1::2].all()
    assert not tri[0::2][behind[0::2]].any() and tri[0::2][~behind[0::2]].any()


def test_nearly_parallel_rays(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two cameras 4 m away at baselines from 1e-9 m to 1 cm: the Gram solve rejects the narrowest (det threshold).

    Validity is the same everywhere; the values agree within the tolerances where the fit is
    well conditioned. A fit of condition number ~(distance / baseline)^2 amplifies the rounding
    of its sums that much in both codes (numpy's own results move as much with the BLAS kernel's
    summation order), so there the tolerance grows with it.
    """
    rng = np.random.default_rng(10)
    rejected = []
    orig = triangulation._solve_gram

    def spy(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X, ok = orig(G)
        rejected.append(int((~ok).sum()))
        return X, ok

    monkeypatch.setattr(triangulation, "_solve_gram", spy)
    bases = np.logspace(-9, -2, 8)
    rots, centres, norm, conf = [], [], [], []
    for base in bases:
        R0 = scenes.look_at(np.array([4.0, 0.0, 1.5]), np.array([0.0, 0.0, 1.0]))
        Rs = np.stack([R0, R0])
        Cs = np.array([[4.0, 0.0, 1.5], [4.0, base, 1.5]])
        xy, cf = scenes.person(Rs, Cs, rng, 17, noise=1e-7)
        rots.append(Rs)
        centres.append(Cs)
        norm.append(xy)
        conf.append(cf)
    arrays = scenes.assemble(rots, centres, norm, conf, 2)
    want = numpy_inputs(arrays, monkeypatch)
    got = native_inputs(arrays)
    for i, base in enumerate(bases):
        scale = max(1.0, 1e-6 * (4.0 / base) ** 2)  # 1 from 1 cm on (condition ~2e5)
        assert_same(LifterInputs(*(a[i : i + 1] for a in got)), LifterInputs(*(a[i : i + 1] for a in want)), scale)
    tri = want.init_state[..., 0] > 0
    assert not tri[bases < 1e-5].any() and tri[bases > 1e-5].all()  # parallel to rounding: nothing triangulated
    assert sum(rejected) > 0


def test_outlier_views_and_inlier_reselection(monkeypatch: pytest.MonkeyPatch) -> None:
    """Three views, the third off by up to about the gate: some points change inliers after the refit."""
    calls = []
    orig = triangulation._solve_weighted

    def spy(c: np.ndarray, G16: np.ndarray) -> np.ndarray:
        calls.append(len(c))
        return orig(c, G16)

    monkeypatch.setattr(triangulation, "_solve_weighted", spy)
    rng = np.random.default_rng(11)
    rots, centres, norm, conf = [], [], [], []
    for _ in range(120):
        R, C = scenes.ring(3, rng)
        xy, cf = scenes.person(R, C, rng, 17, noise=0.01)
        xy[2] += rng.uniform(-0.04, 0.04, (17, 2))
        rots.append(R)
        centres.append(C)
        norm.append(xy)
        conf.append(cf)
    want = check(scenes.assemble(rots, centres, norm, conf, 3), monkeypatch)
    assert len(calls) == 2, "the re-selection branch (again != inliers) was not taken"
    assert want.init_state[..., 0].mean() > 0.9


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (numpy's overflows)
def test_non_finite_values(monkeypatch: pytest.MonkeyPatch) -> None:
    """Huge points (non-finite Gram entries), inf / NaN ray directions and NaN confidences under the mask."""
    rng = np.random.default_rng(12)
    arrays = [a.copy() for a in scenes.scene(rng, [4, 3], damage=0.05)]
    dirs, conf, mask, pn = arrays[0], arrays[2], arrays[3], arrays[4]
    pn[0, 1, 2] = (1e160, -3e159)  # x^2 overflows: the fit weights are 0, the Grams inf
    pn[0, 2, 3] = (1e200, 1.0)
    pn[1, 0, 4] = (-1e155, 1e155)
    dirs[0, 0, 5] = (np.inf, 0.0, np.nan)
    dirs[1, 1, 6] = (-np.inf, 1.0, 0.0)
    mask[1, 2, 7] = True
    conf[1, 2, 7] = np.nan  # NaN confidence under the mask: argmax / min as numpy
    conf[0, 3, 8] = 5.0  # above 1 (not clipped by build_inputs)
    conf[1, :3, 10] = (0.2, np.nan, 0.25)  # single-ray guess: np.argmax takes the (first) NaN
    mask[1, :3, 10] = True
    pn[1, :3, 10] = 0.01
    unmasked = ~mask
    conf[unmasked] = 0.9  # confidences where nothing was observed: ignored
    mask[0, 1, 9] = False  # not observed, though its point is finite and confident: ignored
    want = check(tuple(arrays), monkeypatch)
    assert not want.init_state[0, 2:4, 0].any() and not want.init_state[1, 4, 0]  # non-finite Grams: no fit
    assert want.init_state[1, 10, 1] and want.init_state[0, 0, 0]


def test_non_finite_projection_falls_back_to_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(13)
    arrays = [a.copy() for a in scenes.scene(rng, [3])]
    arrays[5][0, 1, 0, 0] = np.nan
    kwargs = dict(conf_threshold=0.3, reproj_threshold_m=0.1, min_views=2, position_scale_m=4.0, offset_scale_m=0.02)
    assert native.lift_prep(*arrays[:6], **kwargs, centre_fallback=lambda p: np.zeros((len(p), 3))) is None
    assert preprocessing._kernel_inputs(*arrays[:6]) is None
    want = numpy_inputs(tuple(arrays), monkeypatch)
    for name, a, b in zip(want._fields, preprocessing.select("native").build_inputs(*arrays), want, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_other_dtypes_and_layouts(monkeypatch: pytest.MonkeyPatch) -> None:
    """float32 / non-contiguous inputs go through the kernel (converted), an int mask too."""
    rng = np.random.default_rng(14)
    arrays = scenes.scene(rng, [4, 2])
    want = numpy_inputs(arrays, monkeypatch)
    fortran = tuple(np.asfortranarray(a) for a in arrays)
    assert_same(native_inputs(fortran), want)
    as32 = (arrays[0].astype(np.float32), *arrays[1:3], arrays[3].astype(np.int8), *arrays[4:])
    assert_same(native_inputs(as32), numpy_inputs(as32, monkeypatch))


def test_shapes_the_kernel_does_not_take_go_to_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(15)
    arrays = scenes.scene(rng, [3])
    native_build = preprocessing.select("native").build_inputs
    empty = tuple(a[:0] for a in arrays)
    assert preprocessing._kernel_inputs(*empty[:6]) is None
    assert native_build(*empty).ray_features.shape == (0, 3, 17, 14)
    assert build_inputs(*empty).ray_features.shape == (0, 3, 17, 14)
    bad = (arrays[0], arrays[1][0], *arrays[2:])  # (V, 3) centres: not the kernel's form
    assert preprocessing._kernel_inputs(*bad[:6]) is None
    for name, a, b in zip(LifterInputs._fields, native_build(*bad), build_inputs(*bad), strict=True):
        np.testing.assert_array_equal(a, b, err_msg=f"{name}: the wrapper runs the reference (it broadcasts)")


def test_who_calls_the_kernel(lift_prep_calls: list[int]) -> None:
    """select("native") runs the kernel; with an explicit triangulator it runs the reference, which never
    calls the kernel (the same values: the default triangulator is the kernel's)."""
    rng = np.random.default_rng(16)
    arrays = scenes.scene(rng, [3, 2])
    calls = lift_prep_calls
    native_build = preprocessing.select("native").build_inputs
    got = native_build(*arrays)
    assert calls == [1]
    explicit = native_build(*arrays, triangulator=default_triangulator)
    reference = build_inputs(*arrays)
    preprocessing.select("numpy").build_inputs(*arrays)
    assert calls == [1]
    assert_same(got, reference)
    for name, a, b in zip(reference._fields, explicit, build_inputs(*arrays, triangulator=default_triangulator),
                          strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_outputs_are_fresh_arrays() -> None:
    """Each call returns its own writable arrays (no buffer reused between calls); token_mask is the caller's mask."""
    rng = np.random.default_rng(17)
    arrays = scenes.scene(rng, [4])
    first = native_inputs(arrays)
    keep = [a.copy() for a in first]
    second = native_inputs(arrays)
    assert first.token_mask is arrays[3] and second.token_mask is arrays[3]
    for name, a, b, k in zip(first._fields, first, second, keep, strict=True):
        if name != "token_mask":
            assert not np.shares_memory(a, b), name
            assert a.flags.writeable, name
        np.testing.assert_array_equal(a, k, err_msg=name)


def test_kernel_asinh_is_accurate() -> None:
    """The kernel's vectorised asinh (ray offsets) within 2 ulp of long-double asinh, special values exact."""
    rng = np.random.default_rng(18)
    x = np.concatenate(
        [
            rng.uniform(-4, 4, 200_000),
            rng.uniform(-1e-6, 1e-6, 20_000),
            np.exp(rng.uniform(-700, 700, 200_000)) * rng.choice([-1.0, 1.0], 200_000),
            np.array([2.0**-28, np.nextafter(2.0**-28, 0), 2.0**28, np.nextafter(2.0**28, 1e300), 0.5, 1.0, 2.0]),
        ]
    )
    got = native.kernels.kernel_asinh(x)
    want = np.arcsinh(x.astype(np.longdouble))
    ulps = np.abs((got.astype(np.longdouble) - want) / np.spacing(np.abs(want.astype(np.float64))))
    assert float(ulps.max()) <= 2.0, (float(ulps.max()), x[int(np.argmax(ulps))])
    np.testing.assert_array_equal(got.astype(np.float32), np.arcsinh(x).astype(np.float32))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, np.finfo(float).max])
    out = native.kernels.kernel_asinh(special)
    np.testing.assert_array_equal(out[:7], [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324])
    np.testing.assert_array_equal(np.signbit(out[:2]), [False, True])
    np.testing.assert_allclose(out[7], np.arcsinh(special[7]), rtol=1e-15)
