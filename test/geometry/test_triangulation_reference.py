"""``triangulate_robust`` gives the seeded reference results of ``triangulation_cases.py``.

Reference: ``data/triangulation_reference.npz``, computed at commit 045dd5e (before the
speed rework): points within 1e-9 m, inliers, validity and view counts exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.geometry.triangulation import triangulate_robust

from .triangulation_cases import OPTIONS, REFERENCE_FILE, inputs


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE_FILE) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("case", range(len(OPTIONS)), ids=[o[0] for o in OPTIONS])
def test_matches_reference(case: int, reference: dict[str, np.ndarray]) -> None:
    name, views, opts, per_point = OPTIONS[case]
    norm, proj, w, focal = inputs(views, 100 + case, per_point)
    res = triangulate_robust(norm, proj, w, focal, **opts)
    for field, value in res._asdict().items():
        ref = reference[f"{name}_{field}"]
        value = np.asarray(value)
        assert value.shape == ref.shape, field
        if value.dtype == bool or np.issubdtype(value.dtype, np.integer):
            np.testing.assert_array_equal(value, ref, err_msg=field)
        else:
            np.testing.assert_array_equal(np.isnan(value), np.isnan(ref), err_msg=f"{field}: NaN pattern")
            np.testing.assert_allclose(value, ref, atol=1e-9, rtol=1e-9, equal_nan=True, err_msg=field)
