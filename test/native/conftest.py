"""The native-kernel tests need the built kernel: they fail without it.

CI builds it (``pip install -e .``); set ``RUMPL_ALLOW_NO_NATIVE=1`` to skip them
instead where no C compiler is available on purpose.
"""

from __future__ import annotations

import os

import pytest

from rumpl_ros import native


@pytest.fixture(autouse=True)
def _require_native(monkeypatch: pytest.MonkeyPatch) -> None:
    if not native.available():
        message = f"native kernel unavailable: {native.unavailable_reason()}"
        if os.environ.get("RUMPL_ALLOW_NO_NATIVE") == "1":
            pytest.skip(message)
        pytest.fail(message + " (build it with pip install -e .; RUMPL_ALLOW_NO_NATIVE=1 skips)")
    monkeypatch.delenv("RUMPL_NATIVE", raising=False)  # the kernel on, unless a test turns it off


@pytest.fixture
def lift_prep_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list that gets one entry per call of the kernel's ``native.lift_prep`` (which still runs)."""
    calls: list[int] = []
    real = native.lift_prep

    def spy(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(native, "lift_prep", spy)
    return calls
