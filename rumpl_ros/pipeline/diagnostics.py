"""Health report of a lifting session (ROS-free); ``msg_adapters.diagnostics`` makes the message."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .session import LiftingSession

__all__ = ["ERROR", "OK", "WARN", "StatusReport", "session_report"]

OK, WARN, ERROR = 0, 1, 2

#: A camera whose last message is older than this (seconds) is reported stale.
STALE_AFTER_S = 1.0


class StatusReport(NamedTuple):
    """One diagnostic status: level (OK/WARN/ERROR), name, message and key/value details."""

    level: int
    name: str
    message: str
    values: tuple[tuple[str, str], ...]


def session_report(session: LiftingSession, now_ns: int, *, node_name: str = "lifter_node") -> list[StatusReport]:
    """Per camera: rate, age of the last message, calibration, its counters; sync: sets emitted/dropped; lifter:
    latency of the lift and of the whole set (``set_latency_*``: a slow set shows there), sets cut by the
    work caps (``sets_limited``), people not lifted."""
    out: list[StatusReport] = []
    rates = session.camera_rates(now_ns)
    for name, state in session.cameras.items():
        rate, age = rates[name]
        values = [("rate_hz", f"{rate:.1f}"), ("last_message_age_s", f"{age:.3f}" if np.isfinite(age) else "never"),
                  ("calibrated", str(state.camera is not None))]
        values += [(k.split("/")[0], str(v)) for k, v in sorted(session.counters.items()) if k.endswith(f"/{name}")]
        values += [(k.split("/")[0], str(v)) for k, v in sorted(session.pipeline.counters.items())
                   if k.endswith(f"/{name}")]
        if state.camera is None:
            level, msg = ERROR, "no valid calibration (camera_info / extrinsics missing or invalid)"
        elif not np.isfinite(age):
            level, msg = WARN, "no keypoint message received yet"
        elif age > STALE_AFTER_S:
            level, msg = WARN, f"stale: last keypoints {age:.1f} s ago"
        else:
            level, msg = OK, f"{rate:.1f} Hz"
        out.append(StatusReport(level, f"{node_name}: camera {name}", msg, tuple(values)))
    st = session.sync.stats
    sync_values = (("sets_full", str(st.sets_full)), ("sets_partial", str(st.sets_partial)),
                   ("messages_dropped", str(st.dropped)), ("dropped_stale", str(st.dropped_stale)),
                   ("dropped_duplicate", str(st.dropped_duplicate)), ("dropped_overflow", str(st.dropped_overflow)),
                   ("dropped_unmatched", str(st.dropped_unmatched)), ("time_jumps", str(st.time_jumps)))
    jumps = f", {st.time_jumps} time jump{'s' if st.time_jumps != 1 else ''} of the stamps" if st.time_jumps else ""
    out.append(StatusReport(OK, f"{node_name}: synchroniser", f"{st.sets_emitted} sets emitted, "
                            f"{st.dropped} messages dropped{jumps}", sync_values))
    lat = session.pipeline.latency
    c = session.pipeline.counters
    set_lat = session.pipeline.set_latency
    lift_values = (("lift_latency_p50_ms", f"{lat.percentile_ms(50):.2f}"),
                   ("lift_latency_p99_ms", f"{lat.percentile_ms(99):.2f}"),
                   ("set_latency_p99_ms", f"{set_lat.percentile_ms(99):.2f}"),
                   ("set_latency_max_ms", f"{set_lat.percentile_ms(100):.2f}"),
                   ("sets_processed", str(c["sets_processed"])), ("sets_with_skeletons", str(c["sets_with_skeletons"])),
                   ("sets_limited", str(c["sets_limited"])),
                   ("persons_over_max_people", str(c["persons_over_max_people"])),
                   ("persons_not_lifted_single_person", str(c["persons_not_lifted_single_person"])),
                   ("persons_below_min_views", str(c["persons_below_min_views"])),
                   ("unusable_covariances", str(c["unusable_covariances"])),
                   *((key, str(c[key])) for key in ("single_view_with_track", "single_view_without_track",
                                                    "single_view_duplicates", "single_view_no_depth",
                                                    "single_view_reacquired")))
    out.append(StatusReport(OK, f"{node_name}: lifter", f"p50 {lat.percentile_ms(50):.2f} ms, "
                            f"p99 {lat.percentile_ms(99):.2f} ms", lift_values))
    out.append(world_up_report(session, node_name))
    return out


def world_up_report(session: LiftingSession, node_name: str = "lifter_node") -> StatusReport:
    """The world frame's up direction in use: its source, whether it has settled, the people's disagreement.

    WARN while ``auto`` has not seen enough people (the rig's image-up is in use) and where a configured
    ``world_up`` disagrees with the people by more than the estimator's ``disagree_warn_deg``.
    """
    est = session.pipeline.world_up
    st = est.status()
    values = (("up", ", ".join(f"{v:.4f}" for v in st.up)), ("source", st.source), ("settled", str(st.settled)),
              ("torso_directions", str(st.samples)), ("spread_deg", f"{st.spread_deg:.2f}"),
              ("people_up", ", ".join(f"{v:.4f}" for v in st.people_up)),
              ("disagreement_deg", f"{st.disagreement_deg:.2f}"))
    up = f"({st.up[0]:.3f}, {st.up[1]:.3f}, {st.up[2]:.3f})"
    if st.source == "configured" and st.disagreement_deg > est.config.disagree_warn_deg:
        return StatusReport(WARN, f"{node_name}: world up", f"configured {up} disagrees with the people by "
                            f"{st.disagreement_deg:.0f} deg", values)
    if not st.settled:
        return StatusReport(WARN, f"{node_name}: world up", f"{up} from the {st.source}: not settled "
                            f"({st.samples} of {est.config.min_samples} torso directions)", values)
    return StatusReport(OK, f"{node_name}: world up", f"{up} from the {st.source}", values)
