"""``rumpl mhp``: help, and a clear message when the optional extra is missing (runs in any venv)."""

from __future__ import annotations

import pytest

from rumpl_ros.cli.main import build_parser, main
from rumpl_ros.mhp import extra


def test_help_lists_the_actions(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["mhp", "generate", "--help"])
    out = capsys.readouterr().out
    assert "--workers" in out and "--shards" in out and "resumable" in out


def test_generate_without_the_extra_says_how_to_install(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    monkeypatch.setattr(extra, "missing_modules", lambda: ["mediapipe"])
    rc = main(["mhp", "generate", "--out", str(tmp_path), "--shards", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "mediapipe" in err and "make venv-mhp" in err and "requirements-mhp.txt" in err
    assert not list(tmp_path.iterdir())


def test_bank_without_shards_fails_clearly(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    rc = main(["mhp", "bank", "--shards", str(tmp_path), "--out", str(tmp_path / "b.npz")])
    assert rc == 2
    assert "rumpl mhp generate" in capsys.readouterr().err
