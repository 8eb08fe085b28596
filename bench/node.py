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
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion.tsdf import TSDFConfig

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)


def room_mesh():
    """Floor, four walls and six pieces of furniture; returns (mesh, per-face RGB uint8)."""
    import trimesh

    def box(size, center, rgb):
        part = trimesh.creation.box(size)
        part.apply_translation(center)
        return part, rgb

    parts = [
        box((4.0, 4.0, 0.05), (0, 0, -0.025), (150, 140, 130)),
        box((4.0, 0.1, 2.5), (0, 2.05, 1.25), (220, 220, 210)),
        box((4.0, 0.1, 2.5), (0, -2.05, 1.25), (210, 220, 220)),
        box((0.1, 4.0, 2.5), (2.05, 0, 1.25), (220, 210, 220)),
        box((0.1, 4.0, 2.5), (-2.05, 0, 1.25), (215, 215, 215)),
        box((1.2, 0.7, 0.05), (1.0, 1.2, 0.75), (120, 80, 40)),  # table top
        box((0.5, 0.5, 1.2), (-1.5, 1.5, 0.6), (90, 90, 160)),  # cabinet
        box((1.8, 0.8, 0.45), (-0.8, -1.5, 0.225), (60, 120, 60)),  # sofa seat
        box((1.8, 0.2, 0.45), (-0.8, -1.8, 0.675), (60, 120, 60)),  # sofa back
        box((0.8, 0.35, 1.8), (1.7, -1.0, 0.9), (140, 100, 60)),  # bookshelf
        box((0.45, 0.45, 0.45), (0.6, -0.3, 0.225), (180, 60, 50)),  # chair seat
    ]
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    sphere.apply_translation((1.0, 1.2, 0.98))
    parts.append((sphere, (200, 200, 40)))
    mesh = trimesh.util.concatenate([p for p, _ in parts])
    colors = np.concatenate([np.tile(np.array(c, np.uint8), (len(p.faces), 1)) for p, c in parts])
    return mesh, colors


def render_views(n_views: int, width: int, height: int):
    """One camera turn in the room's centre: list of (depth_m, rgb, K, T_world_cam)."""
    from revealnet_core.data.synthetic.render import render_depth

    mesh, face_colors = room_mesh()
    f = 0.8 * width  # about 64 degrees horizontal field of view, like an RGB-D camera
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    views = []
    for k in range(n_views):
        angle = 2 * np.pi * k / n_views
        eye = (0.3 * np.cos(angle), 0.3 * np.sin(angle), 1.4 + 0.1 * np.sin(3 * angle))
        target = (eye[0] + 2 * np.cos(angle), eye[1] + 2 * np.sin(angle), 0.6)
        T = look_at(eye, target)
        depth_m, face = render_depth(mesh, K, T, height, width)
        rgb = np.zeros((height, width, 3), np.uint8)
        rgb[face >= 0] = face_colors[face[face >= 0]]
        views.append((depth_m, rgb, K, T))
    return views


def rss_mb(pid: int) -> float:
    """Resident set size of a process in MiB (from /proc)."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used (from /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--rate-hz', type=float, default=30.0)
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--views', type=int, default=150, help='views in one camera turn')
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
    args = parser.parse_args(argv)

    log_dir = tempfile.mkdtemp(prefix='revealnet_bench_')
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        ROS_DOMAIN_ID=str(random.randint(20, 99)),
        ROS_LOG_DIR=log_dir,
        FASTRTPS_DEFAULT_PROFILES_FILE=os.path.join(REPO, 'config', 'fastdds_shm.xml'),
        RMW_IMPLEMENTATION='rmw_fastrtps_cpp',
        PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''),
        PYTHONUNBUFFERED='1',
    )
    os.environ.update(
        {
            k: env[k]
            for k in (
                'ROS_AUTOMATIC_DISCOVERY_RANGE',
                'ROS_DOMAIN_ID',
                'ROS_LOG_DIR',
                'FASTRTPS_DEFAULT_PROFILES_FILE',
                'RMW_IMPLEMENTATION',
            )
        }
    )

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
        'tsdf.voxel_size_m': args.voxel_size_m,
        'tsdf.max_depth_m': 4.0,
        'fusion.integrate_stride_px': args.integrate_stride_px,
        'untrained_model': not weights,
        'inference.weights_path': weights or '""',
        'inference.score_threshold': 0.5 if weights else 0.0,
    }
    command = [sys.executable, '-m', 'revealnet_ros.node', '--ros-args']
    for name, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        command += ['-p', f'{name}:={text}']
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
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image
    from std_srvs.srv import Trigger

    from msg_adapters import (
        camera_info_from_intrinsics,
        image_from_array,
        image_from_depth_m,
        pose_stamped_from_matrix,
    )

    deadline = time.monotonic() + 120
    while True:
        with open(node_log, 'rb') as f:
            if b'revealnet ready' in f.read():
                break
        if node.poll() is not None or time.monotonic() > deadline:
            print(open(node_log).read())
            raise SystemExit('the node did not start')
        time.sleep(0.1)

    rclpy.init()
    client = rclpy.create_node('revealnet_bench')
    pubs = {
        'color': client.create_publisher(Image, 'color/image', qos_profile_sensor_data),
        'depth': client.create_publisher(Image, 'depth/image', qos_profile_sensor_data),
        'info': client.create_publisher(CameraInfo, 'color/camera_info', qos_profile_sensor_data),
        'pose': client.create_publisher(PoseStamped, 'pose', qos_profile_sensor_data),
    }
    latest = {}

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith('revealnet'):
                latest['values'] = {kv.key: kv.value for kv in status.values}

    client.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        on_diagnostics,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    complete = client.create_client(Trigger, 'revealnet/complete')
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        time.sleep(0.05)
    complete.wait_for_service(timeout_sec=30)

    depth_msgs = [image_from_depth_m(d, '16UC1', 'camera') for d, _, _, _ in views]
    color_msgs = [image_from_array(c, 'rgb8', 'camera') for _, c, _, _ in views]
    K = views[0][2]
    info_msg = camera_info_from_intrinsics(K, args.width, args.height, frame_id='camera')

    rss = {'start': rss_mb(node.pid)}
    cpu_node0, cpu_self0 = cpu_s(node.pid), time.process_time()
    period = 1.0 / args.rate_hz
    n_frames = int(round(args.duration_s * args.rate_hz))
    late = []
    samples = []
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
        k = i % len(views)
        stamp = client.get_clock().now().to_msg()
        pose = pose_stamped_from_matrix(views[k][3], 'map')
        for msg in (info_msg, pose, color_msgs[k], depth_msgs[k]):
            msg.header.stamp = stamp
        pubs['info'].publish(info_msg)
        pubs['pose'].publish(pose)
        pubs['color'].publish(color_msgs[k])
        pubs['depth'].publish(depth_msgs[k])
        if i == len(views) - 1:
            rss['after_first_turn'] = rss_mb(node.pid)
        if i % int(args.rate_hz) == 0:
            samples.append((round(time.monotonic() - start, 1), round(rss_mb(node.pid), 1)))
    publish_s = time.monotonic() - start
    while 'future' in mid and not mid['future'].done():
        time.sleep(0.01)
    mid.setdefault('s', time.monotonic() - mid['t0'] if 't0' in mid else None)
    cpu_node, cpu_self = cpu_s(node.pid) - cpu_node0, time.process_time() - cpu_self0

    # let the queue drain: wait until the fused count stops changing
    previous, stable_since = None, time.monotonic()
    while time.monotonic() - stable_since < 2.0:
        values = latest.get('values', {})
        counted = (values.get('frames_fused'), values.get('frames_dropped'))
        if counted != previous:
            previous, stable_since = counted, time.monotonic()
        time.sleep(0.2)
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
