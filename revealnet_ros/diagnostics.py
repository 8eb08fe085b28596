"""
The ``diagnostic_msgs`` form of a scan session's counters (``/diagnostics``).

The counters themselves are :class:`revealnet_core.pipeline.stats.PipelineStats` (pure Python,
shared with the offline replay); this module only turns a ``StatsSnapshot`` into a
``diagnostic_msgs/DiagnosticArray``.
"""

from revealnet_core.pipeline.stats import StatsSnapshot


def diagnostic_values(snapshot: StatsSnapshot) -> dict[str, str]:
    """Flat ``{key: value}`` strings of a snapshot (the KeyValue list of the status)."""

    def fmt(x: float) -> str:
        return 'nan' if x != x else f'{x:.2f}'

    def fmt_vec(v) -> str:
        return '' if v is None else ' '.join(f'{x:.3f}' for x in v)

    values = {
        'depth_received': str(snapshot.depth_received),
        'color_received': str(snapshot.color_received),
        'pose_received': str(snapshot.pose_received),
        'frames_fused': str(snapshot.frames_fused),
        'frames_dropped': str(snapshot.dropped_total),
    }
    values.update({f'dropped_{cause}': str(n) for cause, n in snapshot.dropped.items()})
    values['requests_refused'] = str(sum(snapshot.refused.values()))
    values.update({f'refused_{cause}': str(n) for cause, n in snapshot.refused.items()})
    values['time_jumps'] = str(snapshot.time_jumps)
    values.update(
        {
            'fusion_latency_p50_ms': fmt(snapshot.fusion_latency_p50_ms),
            'fusion_latency_p95_ms': fmt(snapshot.fusion_latency_p95_ms),
            'fusion_latency_max_ms': fmt(snapshot.fusion_latency_max_ms),
            'integrate_p50_ms': fmt(snapshot.integrate_p50_ms),
            'integrate_p95_ms': fmt(snapshot.integrate_p95_ms),
            'completions': str(snapshot.completions),
            'completion_last_ms': fmt(snapshot.completion_last_ms),
            'objects_last': str(snapshot.objects_last),
            'volume_memory_mb': fmt(snapshot.volume_memory_mb),
            'volume_min_m': fmt_vec(snapshot.volume_min_m),
            'volume_max_m': fmt_vec(snapshot.volume_max_m),
            'keyframes': str(snapshot.keyframes),
            'model_error': snapshot.model_error,
        }
    )
    values.update({str(k): str(v) for k, v in snapshot.extra.items()})
    return values


def diagnostic_array_from_snapshot(
    snapshot: StatsSnapshot,
    stamp,
    name: str = 'revealnet',
    hardware_id: str = 'revealnet',
    previous: StatsSnapshot | None = None,
):
    """
    ``diagnostic_msgs/DiagnosticArray`` with one status describing ``snapshot``.

    Level OK, or WARN when frames were dropped since ``previous`` or the model is unavailable;
    the message names the causes. ``stamp`` is a ``builtin_interfaces/Time``.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    new_drops = {
        cause: n - (previous.dropped.get(cause, 0) if previous else 0)
        for cause, n in snapshot.dropped.items()
    }
    new_drops = {cause: n for cause, n in new_drops.items() if n > 0}
    problems = [f'{cause} x{n}' for cause, n in sorted(new_drops.items())]
    if snapshot.model_error:
        problems.append(f'model unavailable: {snapshot.model_error}')
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = hardware_id
    status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    status.message = '; '.join(problems) if problems else f'{snapshot.frames_fused} frames fused'
    status.values = [KeyValue(key=k, value=v) for k, v in diagnostic_values(snapshot).items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array
