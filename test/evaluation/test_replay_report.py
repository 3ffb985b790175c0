"""The bag report compares the lifter and the triangulation like with like on the joints both return."""

from __future__ import annotations

import numpy as np

from rumpl_ros.evaluation.replay_report import MatchedRows, format_report, score
from rumpl_ros.skeleton import KPSTAR_INDICES, NUM_JOINTS


def _rows() -> MatchedRows:
    rng = np.random.default_rng(0)
    n = 50
    truth = rng.normal(size=(n, NUM_JOINTS, 3))
    tri = truth + 0.03 * rng.normal(size=truth.shape)  # 3 cm per axis
    lifted = truth + 0.02 * rng.normal(size=truth.shape)  # better where both have the joint ...
    missing = rng.random((n, NUM_JOINTS)) < 0.2
    tri[missing] = np.nan  # ... and the lifter adds the joints triangulation lacks, with large errors
    lifted[missing] = truth[missing] + 0.5
    return MatchedRows(stamps_ns=np.arange(n, dtype=np.int64), truth=truth, lifted=lifted, triangulated=tri,
                       matched=np.ones(n, dtype=bool))


def test_kpstar_on_joints_both_have_is_reported_beside_the_plain_kpstar() -> None:
    rows = _rows()
    scores = score(rows)
    lifter, tri = scores["lifter"], scores["triangulation"]
    # the plain KP* rows count different joints: the lifter's extra, worse ones make it look worse
    assert lifter["mpjpe_kpstar_mm"] > tri["mpjpe_kpstar_mm"]
    # on the joints both return it is better, as constructed
    assert lifter["mpjpe_kpstar_common_mm"] < tri["mpjpe_kpstar_common_mm"]
    both = np.isfinite(rows.triangulated).all(-1)[:, KPSTAR_INDICES]
    err = np.linalg.norm(rows.lifted - rows.truth, axis=-1)[:, KPSTAR_INDICES]
    assert abs(lifter["mpjpe_kpstar_common_mm"] - 1000.0 * err[both].mean()) < 1e-6
    assert "| MPJPE KP* mm, joints both have |" in format_report(scores)
