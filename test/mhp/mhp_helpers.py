"""Shared bits of the MHP tests (imported as a plain module: ``test/mhp`` is on ``sys.path``)."""

from __future__ import annotations

import pytest

from rumpl_ros.mhp.extra import missing_modules

#: Modules of the MHP extra that are not importable here.
MISSING = missing_modules()
#: Mark for tests that need anny and mediapipe.
needs_extra = pytest.mark.skipif(
    bool(MISSING),
    reason=f"MHP extra not installed ({', '.join(MISSING)} missing): run `make test-mhp` (builds .venv-mhp)",
)
