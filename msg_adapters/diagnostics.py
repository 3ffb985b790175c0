"""Session health reports -> ``diagnostic_msgs/DiagnosticArray``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .factory import MessageFactory, new_header

__all__ = ["reports_to_diagnostic_array"]


def reports_to_diagnostic_array(
    reports: Sequence[Any], factory: MessageFactory, *, stamp_ns: int, hardware_id: str = "rumpl_ros"
) -> Any:
    """``rumpl_ros.pipeline.diagnostics.StatusReport`` list -> ``DiagnosticArray`` (levels OK=0, WARN=1, ERROR=2)."""
    statuses = [
        factory.new(
            "diagnostic_msgs/msg/DiagnosticStatus",
            level=bytes([int(r.level)]),
            name=str(r.name),
            message=str(r.message),
            hardware_id=hardware_id,
            values=[factory.new("diagnostic_msgs/msg/KeyValue", key=str(k), value=str(v)) for k, v in r.values],
        )
        for r in reports
    ]
    return factory.new("diagnostic_msgs/msg/DiagnosticArray", header=new_header(factory, stamp_ns, ""), status=statuses)
