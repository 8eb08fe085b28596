"""Counters, latency percentiles, throttling and the DiagnosticArray of the node."""

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest

from revealnet_core.pipeline.stats import (
    DROP_CAUSES,
    LatencyWindow,
    PipelineStats,
    WarnThrottle,
)
from revealnet_ros.diagnostics import diagnostic_array_from_snapshot


def test_latency_window_percentiles_against_numpy():
    window = LatencyWindow(capacity=4)
    assert math.isnan(window.percentile_ms(50))
    for s in (0.010, 0.020, 0.030, 0.040, 0.100):  # the first falls out of the window
        window.add(s)
    assert window.count == 5
    assert window.percentile_ms(50) == pytest.approx(np.percentile([20, 30, 40, 100], 50))
    assert window.percentile_ms(95) == pytest.approx(np.percentile([20, 30, 40, 100], 95))
    assert window.max_ms() == pytest.approx(100.0)


def test_stats_count_by_cause():
    stats = PipelineStats()
    for _ in range(3):
        stats.received('depth')
    stats.received('color')
    stats.dropped('no_pose')
    stats.dropped('no_pose')
    stats.dropped('bad_encoding')
    stats.fused(latency_s=0.012, integrate_s=0.008)
    stats.set_volume(3 * 2**20, (0, 0, 0), (1, 2, 3), keyframes=2)
    snap = stats.snapshot()
    assert (snap.depth_received, snap.color_received, snap.frames_fused) == (3, 1, 1)
    assert snap.dropped['no_pose'] == 2 and snap.dropped['bad_encoding'] == 1
    assert snap.dropped_total == 3
    assert snap.fusion_latency_p50_ms == pytest.approx(12.0)
    assert snap.volume_memory_mb == pytest.approx(3.0)
    assert snap.volume_max_m == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match='unknown drop cause'):
        stats.dropped('gremlins')
    with pytest.raises(ValueError, match='unknown stream'):
        stats.received('lidar')


def test_throttle_first_then_once_per_period():
    throttle = WarnThrottle(period_s=10.0)
    assert throttle.should_log('no_pose', 0.0) == (True, 0)
    assert throttle.should_log('no_pose', 1.0) == (False, 0)
    assert throttle.should_log('bad_pose', 1.0) == (True, 0)  # causes are independent
    assert throttle.should_log('no_pose', 5.0) == (False, 0)
    assert throttle.should_log('no_pose', 10.5) == (True, 2)  # two suppressed in between
    assert throttle.should_log('no_pose', 11.0) == (False, 0)


def test_diagnostic_array_levels_and_values():
    stats = PipelineStats()
    stats.fused(0.01, 0.005)
    first = stats.snapshot()
    array = diagnostic_array_from_snapshot(first, Time(sec=5), name='revealnet')
    status = array.status[0]
    assert array.header.stamp.sec == 5
    assert status.level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in status.values}
    assert values['frames_fused'] == '1'
    assert all(f'dropped_{cause}' in values for cause in DROP_CAUSES)
    assert values['refused_empty_volume'] == '0' and values['requests_refused'] == '0'
    stats.dropped('memory_cap', 4)
    second = stats.snapshot()
    status = diagnostic_array_from_snapshot(second, Time(), previous=first).status[0]
    assert status.level == DiagnosticStatus.WARN
    assert status.message == 'memory_cap x4'
    values = {kv.key: kv.value for kv in status.values}
    assert values['dropped_memory_cap'] == '4' and values['frames_dropped'] == '4'
    # no new drop since the previous snapshot: back to OK, the totals stay
    status = diagnostic_array_from_snapshot(second, Time(), previous=second).status[0]
    assert status.level == DiagnosticStatus.OK
