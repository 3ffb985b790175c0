"""The native-kernel tests need the built kernel: they fail without it.

CI builds it (``pip install -e .``); set ``RUMPL_ALLOW_NO_NATIVE=1`` to skip them
instead where no C compiler is available on purpose. A test module that sets
``NEEDS_KERNEL = False`` runs either way.
"""

from __future__ import annotations

import os

import pytest

from rumpl_ros import native


@pytest.fixture(autouse=True)
def _require_native(request: pytest.FixtureRequest) -> None:
    if getattr(request.module, "NEEDS_KERNEL", True) and not native.available():
        message = f"native kernel unavailable: {native.unavailable_reason()}"
        if os.environ.get("RUMPL_ALLOW_NO_NATIVE") == "1":
            pytest.skip(message)
        pytest.fail(message + " (build it with pip install -e .; RUMPL_ALLOW_NO_NATIVE=1 skips)")


@pytest.fixture
def lift_prep_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list that gets one entry per call of the kernel's ``native.kernels.lift_prep`` (which still runs)."""
    calls: list[int] = []
    real = native.kernels.lift_prep

    def spy(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(native.kernels, "lift_prep", spy)
    return calls
