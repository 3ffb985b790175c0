"""Recurring problems are all counted but logged once per decade."""

from __future__ import annotations

import logging
from collections import Counter

import pytest

from rumpl_ros.pipeline.problems import count_problem


def test_counts_everything_logs_per_decade(caplog: pytest.LogCaptureFixture) -> None:
    counters: Counter[str] = Counter()
    log = logging.getLogger("rumpl.test")
    with caplog.at_level(logging.WARNING, logger="rumpl.test"):
        for _ in range(120):
            count_problem(counters, "nan/cam0", "camera 'cam0': NaN keypoints", log)
        count_problem(counters, "nan/cam0", "camera 'cam0': NaN keypoints", log, amount=900)
    assert counters["nan/cam0"] == 1020
    assert [r.getMessage() for r in caplog.records] == [
        "camera 'cam0': NaN keypoints",
        "camera 'cam0': NaN keypoints (10 times so far)",
        "camera 'cam0': NaN keypoints (100 times so far)",
        "camera 'cam0': NaN keypoints (1020 times so far)",
    ]
