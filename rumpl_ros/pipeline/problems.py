"""Counting and logging recurring input problems without flooding the log."""

from __future__ import annotations

import logging
from collections import Counter

__all__ = ["count_problem"]


def count_problem(counters: Counter[str], key: str, message: str, logger: logging.Logger, amount: int = 1) -> None:
    """Add ``amount`` to ``counters[key]``; log ``message`` when the count first reaches 1, 10, 100, ...

    Every occurrence is counted (the counts go to ``/diagnostics``); the log shows
    the first one and then one line per decade with the running count.
    """
    before = counters[key]
    counters[key] = after = before + amount
    if before == 0:
        logger.warning(message)
        return
    decade = 10 ** len(str(before))  # the next power of ten above ``before``
    if after >= decade:
        logger.warning("%s (%d times so far)", message, after)
