"""The runtime lifts the seeded reference batches exactly as before its speed rework.

Reference: ``data/lifter_reference.npz`` (see ``lifter_cases.py``), computed by the runtime
at commit 045dd5e with the model shipped then, kept as ``data/lifter_reference_model.ts``
(the transformer without the pose-prior refiner; the refiner's fast path is checked
against the export in ``test_prior.py``). Joints must agree within 1e-5 m,
validity, view counts and the network inputs exactly (inputs within float32 rounding).
"""

from __future__ import annotations

import numpy as np
import pytest
from lifter_cases import (  # test/model is on sys.path (no __init__)
    REFERENCE_FILE,
    REFERENCE_MODEL,
    cases,
    input_outputs,
    lift_outputs,
)

from rumpl_ros.model.runtime import Lifter

TOL_M = 1e-5


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE_FILE) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def shipped_lifter() -> Lifter:
    """The model the reference was computed with."""
    return Lifter(REFERENCE_MODEL, threads=1)


def _compare(got: dict[str, np.ndarray], want: dict[str, np.ndarray], atol: float) -> None:
    for key, value in got.items():
        ref = want[key]
        assert value.shape == ref.shape, key
        if value.dtype == bool or np.issubdtype(value.dtype, np.integer):
            np.testing.assert_array_equal(value, ref, err_msg=key)
        else:
            np.testing.assert_array_equal(np.isnan(value), np.isnan(ref), err_msg=f"{key}: NaN pattern")
            np.testing.assert_allclose(value, ref, atol=atol, rtol=0, equal_nan=True, err_msg=key)


def test_lift_matches_reference(shipped_lifter: Lifter, reference: dict[str, np.ndarray]) -> None:
    got = lift_outputs(shipped_lifter, cases())
    assert set(got) == {k for k in reference if "_inp_" not in k}
    _compare(got, reference, TOL_M)
    for key, value in got.items():
        if key.endswith("joints_world_m") or key.endswith("confidence"):
            valid = got[key.split("_")[0] + "_valid"]
            assert np.isfinite(value[valid]).all(), key


def test_network_inputs_match_reference(reference: dict[str, np.ndarray]) -> None:
    got = input_outputs(cases())
    assert set(got) == {k for k in reference if "_inp_" in k}
    _compare(got, reference, 1e-6)


def test_repeated_lifts_reuse_nothing_stale(shipped_lifter: Lifter, reference: dict[str, np.ndarray]) -> None:
    """Lifting the batches twice, in another order, gives the same results (no stale per-camera cache)."""
    batches = cases()
    order = list(range(len(batches)))[::-1]
    for _ in range(2):
        for k in order:
            res = shipped_lifter.lift(batches[k])
            np.testing.assert_allclose(
                res.joints_world_m, reference[f"{k}_joints_world_m"], atol=TOL_M, rtol=0, equal_nan=True
            )
