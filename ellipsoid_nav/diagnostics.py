"""
``/diagnostics`` messages for our nodes: one status per node, counters and timings as values.

Both ``perception_node`` and ``planner_node`` report through here, so a monitor (rqt_robot_monitor,
Foxglove, ``ros2 topic echo /diagnostics``) sees the same keys: ``*_ms_median``, ``*_ms_p95``,
``*_ms_last`` and plain counters.
"""
from __future__ import annotations

from typing import Iterable, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np


def timing_values(prefix: str, samples_ms: Iterable[float]) -> dict[str, float]:
    """Return ``{prefix_ms_median, prefix_ms_p95, prefix_ms_last}`` (zeros when no samples)."""
    times = np.asarray(list(samples_ms), dtype=float)
    if times.size == 0:
        return {f'{prefix}_ms_median': 0.0, f'{prefix}_ms_p95': 0.0, f'{prefix}_ms_last': 0.0}
    return {f'{prefix}_ms_median': round(float(np.median(times)), 3),
            f'{prefix}_ms_p95': round(float(np.percentile(times, 95)), 3),
            f'{prefix}_ms_last': round(float(times[-1]), 3)}


def diagnostic_array(name: str, message: str, values: Mapping[str, object], warn: bool,
                     stamp: Time) -> DiagnosticArray:
    """
    Build a one-status ``DiagnosticArray``.

    :param name: status name, conventionally ``'<node>: <role>'``.
    :param message: one human line summarising the state.
    :param values: key/value pairs; values are shown with ``str()``.
    :param warn: level WARN instead of OK (e.g. something was rejected or failed).
    :param stamp: header stamp (the node clock).
    """
    status = DiagnosticStatus(name=name, hardware_id='', message=message)
    status.level = DiagnosticStatus.WARN if warn else DiagnosticStatus.OK
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
