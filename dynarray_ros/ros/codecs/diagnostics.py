# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray) of ``core.diagnostics.StatusReport`` s, and back."""

from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from dynarray_ros.core.diagnostics import StatusReport
from dynarray_ros.ros.codecs.stamps import header


def diagnostic_array(reports: Sequence[StatusReport], stamp) -> DiagnosticArray:
    """Build a ``diagnostic_msgs/DiagnosticArray`` of ``core.diagnostics.StatusReport`` s."""
    msg = DiagnosticArray(header=header(stamp, ''))
    for r in reports:
        msg.status.append(DiagnosticStatus(
            level=bytes([int(r.level)]), name=r.name, message=r.message, hardware_id=r.hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in r.values]))
    return msg


def diagnostic_values(status: DiagnosticStatus) -> dict:
    """Key/values of a ``DiagnosticStatus`` as a dict (for tests and monitoring tools)."""
    return {kv.key: kv.value for kv in status.values}
