"""
Benchmark of live completion: objects following a scan while it streams.

Starts ``revealnet_node`` as a subprocess (loopback only, own ROS domain, the shipped
shared-memory Fast DDS profile) with ``complete_rate_hz`` > 0 and ``periodic_completion: live``,
renders the synthetic room of ``bench/node.py`` from a camera turning once inside it over the
whole stream (so new parts of the room keep coming into view), and publishes colour (rgb8), depth
(16UC1), camera info and PoseStamped at ``--rate-hz``. Each live completion that changed
something publishes a Detection3DArray stamped with the newest frame it covered; its *age* is
the time from that frame's publication to the objects' arrival here (fusion, the wait for the
next completion, the network on the changed tiles, publication). Prints one line per
completion, then a JSON summary, and as its last lines ``live_refresh_hz`` (completions that
published per second of streaming, after the first), ``live_latency_p95_s`` (the ages' 95th
percentile) and ``frames_lost_fraction`` (published frames that were not fused).

    .venv/bin/python bench/live.py                  # 30 s at 30 Hz, 640 x 480
    .venv/bin/python bench/live.py --duration-s 15  # shorter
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
    listen_to_diagnostics,
    node_command,
    render_views,
    ros_environment,
    use_environment,
    wait_ready,
    wait_until_stable,
)
import numpy as np

from revealnet_core.pipeline.live import LiveConfig


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    add_stream_arguments(parser, duration_s=30.0)
    parser.add_argument('--complete-rate-hz', type=float, default=4.0)
    parser.add_argument('--tile-m', type=float, default=LiveConfig().tile_m)
    parser.add_argument('--augmentations', type=int, default=LiveConfig().augmentations)
    parser.add_argument('--torch-threads', type=int, default=1, help="the network process's")
    parser.add_argument('--json', default='', help='also write the results to this file')
    args = parser.parse_args(argv)

    log_dir = tempfile.mkdtemp(prefix='revealnet_live_')
    env = ros_environment(log_dir)
    use_environment(env)
    t0 = time.monotonic()
    views = render_views(args.views, args.width, args.height)
    print(f'rendered {len(views)} views in {time.monotonic() - t0:.1f} s', flush=True)
    params = {
        'pose_source': 'topic',
        'tsdf.max_depth_m': 4.0,
        'inference.score_threshold': 0.5,
        'complete_rate_hz': args.complete_rate_hz,
        'periodic_completion': 'live',
        'live.tile_m': args.tile_m,
        'live.augmentations': args.augmentations,
        'torch_threads': args.torch_threads,
        'mesh_rate_hz': 0.0,
    }
    node_log = os.path.join(log_dir, 'node.log')
    with open(node_log, 'wb') as log_file:
        node = subprocess.Popen(
            node_command(params), env=env, stdout=log_file, stderr=subprocess.STDOUT
        )
        try:
            return run_bench(args, views, node, node_log)
        finally:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(15)
            except subprocess.TimeoutExpired:
                node.kill()


def run_bench(args, views, node, node_log: str) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from vision_msgs.msg import Detection3DArray

    from msg_adapters.types import header_stamp_ns

    wait_ready(node, node_log)
    rclpy.init()
    client = rclpy.create_node('revealnet_live_bench')
    stream = CameraStream(client, views, args.width, args.height)
    latest, completions, lock = {}, [], threading.Lock()
    listen_to_diagnostics(client, latest)
    clock = client.get_clock()

    def on_detections(msg):
        now_ns = clock.now().nanoseconds
        age_s = (now_ns - header_stamp_ns(msg)) / 1e9
        with lock:
            completions.append((time.monotonic(), age_s, len(msg.detections)))
        print(
            f'completion {len(completions)}: newest fused frame {age_s:.2f} s old, '
            f'{len(msg.detections)} objects',
            flush=True,
        )

    latched = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    client.create_subscription(Detection3DArray, 'revealnet/detections', on_detections, latched)
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    threading.Thread(target=executor.spin, daemon=True).start()
    stream.wait_for_subscribers()
    n_frames = int(round(args.duration_s * args.rate_hz))
    period = 1.0 / args.rate_hz
    start = time.monotonic()
    for i in range(n_frames):
        target = start + i * period
        now = time.monotonic()
        if now < target:
            time.sleep(target - now)
        stream.publish(min(len(views) - 1, i * len(views) // n_frames))  # one turn in all
    end = time.monotonic()

    # the queue drains and the last completions come in: wait until the counts stop changing
    def counts():
        with lock:
            return latest.get('values', {}).get('frames_fused'), len(completions)

    wait_until_stable(counts, 3.0)
    values = dict(latest.get('values', {}))
    with lock:
        during = [c for c in completions if c[0] <= end]
        ages = [c[1] for c in completions]
    first = during[0][0] if during else end
    refresh_hz = (len(during) - 1) / (end - first) if len(during) > 1 and end > first else 0.0
    fused = int(values.get('frames_fused', 0))
    result = {
        'image': f'{args.width}x{args.height}',
        'rate_hz': args.rate_hz,
        'duration_s': round(end - start, 1),
        'frames_published': n_frames,
        'frames_fused': fused,
        'frames_dropped': int(values.get('frames_dropped', 0)),
        'complete_rate_hz': args.complete_rate_hz,
        'live_tile_m': args.tile_m,
        'live_augmentations': args.augmentations,
        'torch_threads': args.torch_threads,
        'completions_published': len(ages),
        'completions_during_stream': len(during),
        'first_objects_after_s': round(first - start, 2) if during else None,
        'latency_p50_s': round(float(np.percentile(ages, 50)), 3) if ages else None,
        'completion_last_ms': values.get('completion_last_ms'),
        'load_avg_1min': os.getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=1)
    executor.shutdown()
    client.destroy_node()
    rclpy.try_shutdown()
    print(f'live_refresh_hz: {refresh_hz:.2f}')
    p95 = float(np.percentile(ages, 95)) if ages else float('nan')
    print(f'live_latency_p95_s: {p95:.2f}')
    print(f'frames_lost_fraction: {max(0, n_frames - fused) / n_frames:.4f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
