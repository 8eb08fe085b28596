"""
Benchmark of the live node: 640x480 RGB-D at 30 Hz from another process.

Starts ``revealnet_node`` as a subprocess (loopback only, own ROS domain, the shipped
shared-memory Fast DDS profile), renders a synthetic room (4 x 4 x 2.5 m with furniture) from a
camera turning around inside it, and publishes colour (rgb8), depth (16UC1), camera info and
PoseStamped at ``--rate-hz`` for ``--duration-s``. The views loop, so the room is covered after
the first turn and the volume must stop growing. Reports frames published / received / fused /
dropped (by cause), node-side fusion latency p50/p95 (message arrival -> fused), the node's RSS
at start, after the first turn and at the end, and the latency of ``~/complete`` on the room
after the stream (with ``--complete-during-stream`` also half-way through it, while frames keep
arriving).

    .venv/bin/python bench/node.py                  # the full 60 s run
    .venv/bin/python bench/node.py --duration-s 15  # shorter
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

from harness import (
    add_stream_arguments,
    CameraStream,
    cpu_s,
    listen_to_diagnostics,
    node_command,
    render_views,
    ros_environment,
    rss_mb,
    use_environment,
    wait_ready,
    wait_until_stable,
)
import numpy as np

from revealnet_core.fusion.tsdf import TSDFConfig
from revealnet_core.inference.predictor import InferenceConfig


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    add_stream_arguments(parser, duration_s=60.0)
    parser.add_argument('--voxel-size-m', type=float, default=TSDFConfig().voxel_size_m)
    parser.add_argument('--integrate-stride-px', type=int, default=1)
    parser.add_argument(
        '--weights',
        default='',
        help="checkpoint for ~/complete; '' = shipped if present, else untrained",
    )
    parser.add_argument('--json', default='', help='also write the results to this file')
    parser.add_argument(
        '--complete-during-stream',
        action='store_true',
        help='also call ~/complete half-way through the stream',
    )
    parser.add_argument(
        '--network-in-thread',
        action='store_true',
        help='run the network in a thread of the node (network_process false), as before',
    )
    parser.add_argument(
        '--precision',
        default=InferenceConfig().precision,
        choices=('auto', 'fp32', 'bf16'),
        help='inference.precision of the node (default: the node default, %(default)s)',
    )
    args = parser.parse_args(argv)

    log_dir = tempfile.mkdtemp(prefix='revealnet_bench_')
    env = ros_environment(log_dir)
    use_environment(env)

    from revealnet_core.inference import DEFAULT_WEIGHTS

    weights = args.weights or (DEFAULT_WEIGHTS if os.path.exists(DEFAULT_WEIGHTS) else '')
    t0 = time.monotonic()
    views = render_views(args.views, args.width, args.height)
    print(
        f'rendered {len(views)} views of {args.width}x{args.height} in '
        f'{time.monotonic() - t0:.1f} s',
        flush=True,
    )

    params = {
        'pose_source': 'topic',
        'network_process': not args.network_in_thread,
        'inference.precision': args.precision,
        'tsdf.voxel_size_m': args.voxel_size_m,
        'tsdf.max_depth_m': 4.0,
        'fusion.integrate_stride_px': args.integrate_stride_px,
        'untrained_model': not weights,
        'inference.weights_path': weights or '""',
        'inference.score_threshold': 0.5 if weights else 0.0,
    }
    command = node_command(params)
    node_log = os.path.join(log_dir, 'node.log')
    log_file = open(node_log, 'wb')
    node = subprocess.Popen(command, env=env, stdout=log_file, stderr=subprocess.STDOUT)
    try:
        return run_bench(args, views, node, node_log, weights)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(15)
        except subprocess.TimeoutExpired:
            node.kill()
        log_file.close()


def run_bench(args, views, node, node_log: str, weights: str) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    wait_ready(node, node_log)
    rclpy.init()
    client = rclpy.create_node('revealnet_bench')
    stream = CameraStream(client, views, args.width, args.height)
    latest = {}
    listen_to_diagnostics(client, latest)
    complete = client.create_client(Trigger, 'revealnet/complete')
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    stream.wait_for_subscribers()
    complete.wait_for_service(timeout_sec=30)

    rss = {'start': rss_mb(node.pid)}
    cpu_node0, cpu_self0 = cpu_s(node.pid), time.process_time()
    period = 1.0 / args.rate_hz
    n_frames = int(round(args.duration_s * args.rate_hz))
    late = []
    samples = []
    received = []  # the node's depth_received once per second (its /diagnostics)
    mid = {}  # ~/complete called half-way, while frames stream in
    start = time.monotonic()
    for i in range(n_frames):
        if args.complete_during_stream and i == n_frames // 2:
            mid['t0'], mid['future'] = time.monotonic(), complete.call_async(Trigger.Request())
        if 'future' in mid and 's' not in mid and mid['future'].done():
            mid['s'] = time.monotonic() - mid['t0']
        target = start + i * period
        now = time.monotonic()
        if now < target:
            time.sleep(target - now)
        late.append(time.monotonic() - target)
        stream.publish(i % len(views))
        if i == len(views) - 1:
            rss['after_first_turn'] = rss_mb(node.pid)
        if i % int(args.rate_hz) == 0:
            samples.append((round(time.monotonic() - start, 1), round(rss_mb(node.pid), 1)))
            received.append(int(latest.get('values', {}).get('depth_received', 0)))
    publish_s = time.monotonic() - start
    while 'future' in mid and not mid['future'].done():
        time.sleep(0.01)
    mid.setdefault('s', time.monotonic() - mid['t0'] if 't0' in mid else None)
    cpu_node, cpu_self = cpu_s(node.pid) - cpu_node0, time.process_time() - cpu_self0

    # let the queue drain: wait until the fused count stops changing
    wait_until_stable(
        lambda: tuple(latest.get('values', {}).get(k) for k in ('frames_fused', 'frames_dropped')),
        2.0,
    )
    rss['end'] = rss_mb(node.pid)
    values = dict(latest['values'])

    t0 = time.monotonic()
    future = complete.call_async(Trigger.Request())
    while not future.done():
        time.sleep(0.01)
    complete_s = time.monotonic() - t0
    response = future.result()
    summary = json.loads(response.message) if response.success else {}

    dropped = {
        k[len('dropped_') :]: int(v)
        for k, v in values.items()
        if k.startswith('dropped_') and int(v)
    }
    result = {
        'image': f'{args.width}x{args.height}',
        'rate_hz': args.rate_hz,
        'duration_s': round(publish_s, 1),
        'voxel_size_m': args.voxel_size_m,
        'integrate_stride_px': args.integrate_stride_px,
        'frames_published': n_frames,
        'publisher_late_p95_ms': round(float(np.percentile(late, 95)) * 1e3, 1),
        'depth_received': int(values['depth_received']),
        'pose_received': int(values['pose_received']),
        'frames_fused': int(values['frames_fused']),
        'frames_dropped': int(values['frames_dropped']),
        'dropped_by_cause': dropped,
        'fusion_latency_p50_ms': float(values['fusion_latency_p50_ms']),
        'fusion_latency_p95_ms': float(values['fusion_latency_p95_ms']),
        'fusion_latency_max_ms': float(values['fusion_latency_max_ms']),
        'integrate_p50_ms': float(values['integrate_p50_ms']),
        'integrate_p95_ms': float(values['integrate_p95_ms']),
        'volume_memory_mb': float(values['volume_memory_mb']),
        'volume_min_m': values['volume_min_m'],
        'volume_max_m': values['volume_max_m'],
        'keyframes': int(values['keyframes']),
        'node_rss_mb': {k: round(v, 1) for k, v in rss.items()},
        'node_rss_samples_s_mb': samples,
        'depth_received_per_s': ' '.join(str(n) for n in received),
        'node_cpu_ms_per_frame': round(cpu_node / n_frames * 1e3, 1),
        'publisher_cpu_ms_per_frame': round(cpu_self / n_frames * 1e3, 1),
        'complete_while_streaming_s': None if mid.get('s') is None else round(mid['s'], 3),
        'complete_while_streaming_success': bool(
            'future' in mid and mid['future'].result().success
        ),
        'complete_s': round(complete_s, 3),
        'complete_success': bool(response.success),
        'complete_message': response.message if not response.success else '',
        'complete_network_s': summary.get('completion_s'),
        'objects': len(summary.get('objects', [])),
        'model': weights or 'untrained',
        'network_process': not args.network_in_thread,
        'precision': args.precision,
        'load_avg_1min': os.getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=1)
    executor.shutdown()
    client.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
