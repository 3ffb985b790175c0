"""``model.preprocessing.select``: which preprocessing runs, and why.

The kernels' values against the references are checked in ``test_lift_prep.py`` and
``test_undistort_native.py``; here the choice: ``"auto"`` takes both kernels where they
are built (as here), ``"numpy"`` the reference functions themselves, ``"native"`` fails
with the reason where a kernel is missing, ``"auto"`` then falls back per kernel, and
unknown kinds are refused. A missing kernel is simulated with test doubles of the
kernels' ``available`` / ``unavailable_reason`` functions.
"""

from __future__ import annotations

import logging

import pytest

from rumpl_ros import native
from rumpl_ros.geometry.projection import pixels_to_normalized_many
from rumpl_ros.model import features, preprocessing
from rumpl_ros.model.errors import ModelError

NEEDS_KERNEL = False  # (test/native/conftest.py: these tests run without the built kernels too)
built = pytest.mark.skipif(
    not (native.available() and native.undistort.available()), reason="the kernels are not built here"
)


@pytest.fixture
def fresh(monkeypatch: pytest.MonkeyPatch) -> None:
    """An empty selection cache for this test (the module's own is left as it was)."""
    monkeypatch.setattr(preprocessing, "_SELECTED", {})


def _without(monkeypatch: pytest.MonkeyPatch, module: object, reason: str) -> None:
    """Test double: ``module``'s kernel reported as not built (its ``available`` / ``unavailable_reason``)."""
    monkeypatch.setattr(module, "available", lambda: False)
    monkeypatch.setattr(module, "unavailable_reason", lambda: reason)


def test_numpy_is_the_references() -> None:
    prep = preprocessing.select("numpy")
    assert prep.name == "numpy" and prep.reason
    assert prep.build_inputs is features.build_inputs
    assert prep.normalize is pixels_to_normalized_many


@built
def test_auto_is_native_where_built() -> None:
    auto = preprocessing.select()
    assert auto == preprocessing.select("auto") == preprocessing.select("native")
    assert auto.name == "native" and auto.reason == ""
    assert auto.build_inputs is preprocessing._native_build_inputs
    assert auto.normalize is preprocessing._native_normalize


def test_cached_per_kind() -> None:
    for kind in ("auto", "numpy"):
        assert preprocessing.select(kind) is preprocessing.select(kind)
    assert preprocessing.PREPROCESSING == ("auto", "native", "numpy")


@pytest.mark.parametrize("kind", ["", "NATIVE", "c", "onnxruntime", None])
def test_unknown_kind(kind: object) -> None:
    with pytest.raises(ValueError, match="preprocessing must be one of"):
        preprocessing.select(kind)  # type: ignore[arg-type]


def test_native_without_a_kernel_raises(monkeypatch: pytest.MonkeyPatch, fresh: None) -> None:
    _without(monkeypatch, native.kernels, "no compiler here")
    with pytest.raises(ModelError, match="lift_prep kernel: no compiler here"):
        preprocessing.select("native")
    monkeypatch.setattr(preprocessing, "_SELECTED", {})
    _without(monkeypatch, native.undistort, "not built")
    with pytest.raises(ModelError, match="undistortion kernel: not built"):
        preprocessing.select("native")
    assert preprocessing.select("numpy").name == "numpy"  # the references still run


def test_auto_without_kernels_is_numpy(
    monkeypatch: pytest.MonkeyPatch, fresh: None, caplog: pytest.LogCaptureFixture
) -> None:
    _without(monkeypatch, native.kernels, "no compiler here")
    _without(monkeypatch, native.undistort, "not built")
    with caplog.at_level(logging.INFO, logger="rumpl.preprocessing"):
        auto = preprocessing.select("auto")
        preprocessing.select("auto")
    assert auto.name == "numpy"
    assert auto.build_inputs is features.build_inputs and auto.normalize is pixels_to_normalized_many
    assert "no compiler here" in auto.reason and "not built" in auto.reason and "still runs" not in auto.reason
    logged = [r.message for r in caplog.records]
    assert logged.count(f"native preprocessing unavailable, using numpy: {auto.reason}") == 1


@built
def test_auto_falls_back_per_kernel(monkeypatch: pytest.MonkeyPatch, fresh: None) -> None:
    """One kernel missing: the other still runs; the name is "native" only with both."""
    with monkeypatch.context() as m:
        _without(m, native.kernels, "no compiler here")
        auto = preprocessing.select("auto")
        assert auto.name == "numpy" and auto.build_inputs is features.build_inputs
        assert auto.normalize is preprocessing._native_normalize
        assert "lift_prep kernel: no compiler here" in auto.reason and "undistortion kernel still runs" in auto.reason
    monkeypatch.setattr(preprocessing, "_SELECTED", {})
    _without(monkeypatch, native.undistort, "not built")
    auto = preprocessing.select("auto")
    assert auto.name == "numpy" and auto.normalize is pixels_to_normalized_many
    assert auto.build_inputs is preprocessing._native_build_inputs
    assert "undistortion kernel: not built" in auto.reason and "lift_prep kernel still runs" in auto.reason
