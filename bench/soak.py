"""
Fault soak of the live node: 30 Hz RGB-D for ``--duration-s`` (default 10 min) with faults.

Starts ``revealnet_node`` (loopback, own ROS domain, the shipped Fast DDS profile) with a
``volume_path`` and streams a synthetic room (see ``harness.render_views``) at ``--rate-hz``.
About ``--fault-rate`` of the frames are replaced by a fault drawn at random from ``FAULTS``
(each has the drop causes it must produce), and events are mixed in: clock jumps (one frame
stamped 1000 s ahead; stamps looping back by 200 s), bursts of valid frames sent at once, and
calls of ``~/complete`` and ``~/save`` while frames stream. Half-way the stream pauses, the node
saves its volume and is killed with SIGKILL, restarted from ``volume_path``, and its first save is
compared with the last one before the kill.

It prints (and writes with ``--json``): valid frames sent vs received vs fused, the drops per
cause observed vs those the injected faults must cause, the clock jumps seen vs injected, the
node's RSS over time (and how much the last half of the run varies), whether the restarted volume
equals the last saved one, and whether the node ever logged a traceback.

    .venv/bin/python bench/soak.py                   # the 10-minute soak
    .venv/bin/python bench/soak.py --duration-s 60   # a short one
"""

import argparse
from collections import Counter
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time

from harness import (
    add_stream_arguments,
    node_command,
    render_views,
    ros_environment,
    rss_mb,
    use_environment,
    wait_ready,
)
import numpy as np

# fault -> the drop causes it must add (each dropped input counted once, under one cause)
FAULTS = {
    'bad_encoding': {'bad_encoding': 1},  # depth as yuv422
    'nan_depth': {'invalid_depth': 1},  # 32FC1, every pixel NaN
    'zero_depth': {'invalid_depth': 1},  # 16UC1, every pixel 0
    'short_buffer': {'size_mismatch': 1},  # depth data shorter than step * height
    'color_size': {'size_mismatch': 1},  # colour of half the size: dropped, depth fused alone
    'huge_camera_info': {'bad_camera_info': 1},  # 100000 x 100000 plumb_bob; frame still fused
    'nan_pose': {'bad_pose': 1, 'no_pose': 1},  # the pose, then its depth frame
    'zero_quaternion': {'bad_pose': 1, 'no_pose': 1},
    'wrong_pose_frame': {'pose_frame_mismatch': 1, 'no_pose': 1},
    'missing_pose': {'no_pose': 1},
    'far_pose': {'memory_cap': 1},  # translated by 1e15 m: the volume would not fit
}
FUSED_FAULTS = ('color_size', 'huge_camera_info')  # the depth frame is valid and is fused
EVENTS = ('future_stamp', 'loop_back', 'burst', 'complete', 'save')


class Client:
    """The publishing side: an rclpy node with the node's inputs, services and /diagnostics."""

    def __init__(self, args, views):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image
        from std_srvs.srv import Trigger

        from msg_adapters import camera_info_from_intrinsics, image_from_array, image_from_depth_m

        self.Trigger = Trigger
        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('revealnet_soak')
        qos = qos_profile_sensor_data
        self.pubs = {
            'color': self.node.create_publisher(Image, 'color/image', qos),
            'depth': self.node.create_publisher(Image, 'depth/image', qos),
            'info': self.node.create_publisher(CameraInfo, 'color/camera_info', qos),
            'pose': self.node.create_publisher(PoseStamped, 'pose', qos),
        }
        self.latest = {}  # the last /diagnostics values and when they arrived

        def on_diagnostics(msg):
            for status in msg.status:
                if status.name.startswith('revealnet'):
                    values = {kv.key: kv.value for kv in status.values}
                    self.latest = {'values': values, 't': time.monotonic()}

        self.node.create_subscription(
            DiagnosticArray,
            '/diagnostics',
            on_diagnostics,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.services = {
            name: self.node.create_client(Trigger, f'revealnet/{name}')
            for name in ('complete', 'save')
        }
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()

        self.K = views[0][2]
        self.width, self.height = args.width, args.height
        self.depth = [image_from_depth_m(d, '16UC1', 'camera') for d, _, _, _ in views]
        self.color = [image_from_array(c, 'rgb8', 'camera') for _, c, _, _ in views]
        self.info = camera_info_from_intrinsics(self.K, args.width, args.height, frame_id='camera')
        self.PoseStamped = PoseStamped
        self.sent_by_stream = Counter()  # messages published per stream
        self.Image = Image
        self.CameraInfo = CameraInfo
        self.image_from_array = image_from_array
        self.image_from_depth_m = image_from_depth_m
        self.camera_info_from_intrinsics = camera_info_from_intrinsics

    def wait_connected(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while any(p.get_subscription_count() == 0 for p in self.pubs.values()):
            if time.monotonic() > deadline:
                raise SystemExit('the node did not subscribe')
            time.sleep(0.05)
        for client in self.services.values():
            client.wait_for_service(timeout_sec=timeout_s)

    def call(self, name: str):
        """Call a Trigger service without waiting; returns the future."""
        return self.services[name].call_async(self.Trigger.Request())

    def wait(self, future, timeout_s: float = 300.0):
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise SystemExit('a service call did not answer')
            time.sleep(0.01)
        return future.result()

    def call_until_answered(self, name: str, retry_s: float = 5.0, timeout_s: float = 120.0):
        """
        Call a Trigger service, again every ``retry_s`` until one call answers: after a restart
        the dead node's service is still known to discovery for a while, so a first request
        may go nowhere.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            future = self.call(name)
            t = time.monotonic()
            while not future.done() and time.monotonic() - t < retry_s:
                time.sleep(0.01)
            if future.done():
                return future.result()
        raise SystemExit(f'~/{name} did not answer after the restart')

    def settled(self, quiet_s: float = 2.0, timeout_s: float = 120.0) -> dict:
        """The /diagnostics values once the fused and dropped counts stopped changing."""
        previous, since, deadline = None, time.monotonic(), time.monotonic() + timeout_s
        start = time.monotonic()
        while time.monotonic() - since < quiet_s and time.monotonic() < deadline:
            latest = self.latest
            values = latest.get('values', {}) if latest.get('t', 0) > start else {}
            counted = (values.get('frames_fused'), values.get('frames_dropped'))
            if counted != previous or not values:
                previous, since = counted, time.monotonic()
            time.sleep(0.1)
        return dict(self.latest['values'])

    def publish(self, k: int, stamp_ns: int, T: np.ndarray, fault: str | None = None) -> None:
        """Publish view ``k`` stamped ``stamp_ns`` (camera info, pose, colour, depth)."""
        from builtin_interfaces.msg import Time

        from msg_adapters import pose_stamped_from_matrix
        from msg_adapters.types import stamp_from_ns

        sec, nanosec = stamp_from_ns(stamp_ns)
        stamp = Time(sec=sec, nanosec=nanosec)
        info, color, depth = self.info, self.color[k], self.depth[k]
        pose = pose_stamped_from_matrix(T, 'map')
        if fault == 'bad_encoding':
            depth = self.Image(
                encoding='yuv422',
                height=self.height,
                width=self.width,
                step=2 * self.width,
                data=bytes(2 * self.width * self.height),
            )
        elif fault == 'nan_depth':
            nan = np.full((self.height, self.width), np.nan, np.float32)
            depth = self.image_from_depth_m(nan, '32FC1', 'camera')
        elif fault == 'zero_depth':
            depth = self.image_from_depth_m(
                np.zeros((self.height, self.width), np.float32), '16UC1', 'camera'
            )
        elif fault == 'short_buffer':
            depth = self.Image(
                encoding='16UC1',
                height=self.height,
                width=self.width,
                step=2 * self.width,
                data=bytes(self.depth[k].data)[: self.width * self.height],
            )
        elif fault == 'color_size':
            half = np.ascontiguousarray(self.color_array(k)[::2, ::2])
            color = self.image_from_array(half, 'rgb8', 'camera')
        elif fault == 'huge_camera_info':
            K = np.array([[5e4, 0, 5e4], [0, 5e4, 5e4], [0, 0, 1.0]])
            info = self.camera_info_from_intrinsics(K, 100000, 100000, frame_id='camera')
            info.distortion_model = 'plumb_bob'
            info.d = [0.1, 0.01, 0.0, 0.0, 0.0]
        elif fault == 'nan_pose':
            pose.pose.position.x = float('nan')
        elif fault == 'zero_quaternion':
            q = pose.pose.orientation
            q.x = q.y = q.z = q.w = 0.0
        elif fault == 'wrong_pose_frame':
            pose.header.frame_id = 'odom'
        elif fault == 'far_pose':
            pose.pose.position.x += 1e15
        for msg in (info, pose, color, depth):
            msg.header.stamp = stamp
            if msg is not pose:
                msg.header.frame_id = 'camera'
        self.pubs['info'].publish(info)
        if fault != 'missing_pose':
            self.pubs['pose'].publish(pose)
        self.pubs['color'].publish(color)
        self.pubs['depth'].publish(depth)
        self.sent_by_stream['depth'] += 1
        self.sent_by_stream['color'] += 1
        self.sent_by_stream['pose'] += fault != 'missing_pose'

    def color_array(self, k: int) -> np.ndarray:
        msg = self.color[k]
        return np.frombuffer(bytes(msg.data), np.uint8).reshape(self.height, self.width, 3)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown()


class NodeProcess:
    """The node under test, restartable; its log is kept across restarts."""

    def __init__(self, params: dict, env: dict, log_path: str):
        self.params, self.env, self.log_path = params, env, log_path
        self.process = None

    def start(self) -> None:
        with open(self.log_path, 'ab') as log:
            log.write(b'\n==== start\n')
            offset = log.tell()
            self.process = subprocess.Popen(
                node_command(self.params), env=self.env, stdout=log, stderr=subprocess.STDOUT
            )
        wait_ready(self.process, self.log_path, offset=offset)

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(30)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.process.kill()

    def log(self) -> str:
        with open(self.log_path, errors='replace') as f:
            return f.read()


def volume_arrays(path: str) -> dict:
    """Every array of a saved volume file (TSDF, weights, colour, keyframes, metadata)."""
    from revealnet_core.fusion import TSDFVolume

    TSDFVolume.load(path)  # it loads (validated) ...
    with np.load(path, allow_pickle=False) as data:  # ... and these are all it holds
        return {k: data[k] for k in data.files}


def same_volume(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


class Stream:
    """Frames, faults and events of one phase; counts what it sent."""

    def __init__(self, args, client: Client, views, rng: random.Random):
        self.args, self.client, self.views, self.rng = args, client, views, rng
        self.sent = Counter()  # valid frames, faults and events
        self.expected = Counter()  # drop causes the faults must produce
        self.offset_ns = 0  # added to the clock: loop-backs move it back
        self.k = 0
        self.calls = []  # (name, future)
        self.events = [e for e in args.events.split(',') if e]
        unknown = set(self.events) - set(EVENTS)
        if unknown:
            raise SystemExit(f'unknown events {sorted(unknown)}; known: {EVENTS}')

    def stamp_ns(self) -> int:
        return self.client.node.get_clock().now().nanoseconds + self.offset_ns

    def valid(self, stamp_ns: int | None = None) -> None:
        k = self.k % len(self.views)
        self.client.publish(k, self.stamp_ns() if stamp_ns is None else stamp_ns, self.views[k][3])
        self.sent['valid frames'] += 1
        self.k += 1

    def completing(self) -> bool:
        return any(name == 'complete' and not f.done() for name, f in self.calls)

    def step(self, since_fault: int) -> int:
        """
        One frame slot: a valid frame, a fault or an event; returns frames since the last fault.
        While a completion runs only valid frames are sent (the network may starve the node's
        callbacks, and a fault that never arrived could not be counted).
        """
        args, rng = self.args, self.rng
        if self.completing():
            self.valid()
            self.sent['valid frames while completing'] += 1
            return since_fault + 1
        if since_fault >= 3 and rng.random() < args.fault_rate:
            fault = rng.choice(list(FAULTS))
            k = self.k % len(self.views)
            self.client.publish(k, self.stamp_ns(), self.views[k][3], fault)
            self.k += 1
            self.sent[fault] += 1
            self.expected.update(FAULTS[fault])
            if fault in FUSED_FAULTS:
                self.sent['valid frames'] += 1
            return 0
        if since_fault >= 3 and self.events and rng.random() < args.event_rate:
            event = rng.choice(self.events)
            self.sent[event] += 1
            if event == 'future_stamp':
                self.valid(self.stamp_ns() + 1000 * 10**9)
            elif event == 'loop_back':
                self.offset_ns -= 200 * 10**9
                self.valid()
            elif event == 'burst':
                for _ in range(10):
                    self.valid()
            else:
                self.calls.append((event, self.client.call(event)))
            return 0 if event in ('future_stamp', 'loop_back') else since_fault + 1
        self.valid()
        return since_fault + 1

    def run(self, n_frames: int, node: NodeProcess, rss: list, t0: float) -> None:
        period = 1.0 / self.args.rate_hz
        start = time.monotonic()
        since_fault = 3
        next_sample = start
        for i in range(n_frames):
            target = start + i * period
            now = time.monotonic()
            if now < target:
                time.sleep(target - now)
            since_fault = self.step(since_fault)
            if time.monotonic() >= next_sample:
                rss.append((round(time.monotonic() - t0, 1), round(rss_mb(node.process.pid), 1)))
                next_sample += 1.0
        for _ in range(3):  # let the last fault's frame resolve (pose gaps need a later pose)
            time.sleep(period)
            self.valid()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    add_stream_arguments(parser, duration_s=600.0)
    parser.add_argument('--fault-rate', type=float, default=0.05, help='share of faulty frames')
    parser.add_argument('--event-rate', type=float, default=0.004, help='share of events')
    parser.add_argument(
        '--events', default=','.join(EVENTS), help=f'comma-separated subset of {EVENTS}'
    )
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--weights', default='', help="'' = the shipped weights")
    parser.add_argument('--json', default='', help='also write the results to this file')
    args = parser.parse_args(argv)

    from revealnet_core.inference import DEFAULT_WEIGHTS

    work = tempfile.mkdtemp(prefix='revealnet_soak_')
    env = ros_environment(work)
    use_environment(env)
    t = time.monotonic()
    views = render_views(args.views, args.width, args.height)
    print(f'rendered {len(views)} views in {time.monotonic() - t:.1f} s', flush=True)
    volume_path = os.path.join(work, 'volume.npz')
    params = {
        'pose_source': 'topic',
        'tsdf.max_depth_m': 4.0,
        'inference.weights_path': args.weights or DEFAULT_WEIGHTS,
        'volume_path': volume_path,
        'warn_throttle_s': 30.0,
        'mesh_rate_hz': 0.0,
    }
    node = NodeProcess(params, env, os.path.join(work, 'node.log'))
    node.start()
    client = Client(args, views)
    rng = random.Random(args.seed)
    try:
        return soak(args, client, node, views, rng, volume_path)
    finally:
        client.close()
        node.stop()


def soak(args, client, node, views, rng, volume_path) -> int:
    client.wait_connected()
    n_half = int(round(args.duration_s * args.rate_hz / 2))
    rss = []
    t0 = time.monotonic()
    phases = []
    restart = {}
    starts = []  # index of each node process's first RSS sample
    for phase in range(2):
        starts.append(len(rss))
        stream = Stream(args, client, views, rng)
        stream.run(n_half, node, rss, t0)
        for _, future in stream.calls:
            client.wait(future)
        values = client.settled()
        phases.append((stream, values))
        if phase == 0:
            response = client.wait(client.call('save'))
            if not response.success:
                raise SystemExit(f'~/save failed: {response.message}')
            saved = volume_arrays(volume_path)
            node.kill()  # everything after the save is lost, by design
            t = time.monotonic()
            node.start()
            client.wait_connected()
            restart['restart_s'] = round(time.monotonic() - t, 1)
            response = client.call_until_answered('save')  # the restarted volume, unchanged
            restart['restarted_equals_saved'] = bool(
                response.success and same_volume(saved, volume_arrays(volume_path))
            )
            restart['saved_frames'] = int(saved['frames_integrated'])
    return report(args, phases, rss, starts, restart, node, client.sent_by_stream)


def _variation_pct(samples: list) -> float:
    """(max - min) / mean of the last half of ``samples`` ((t, MB) pairs), in percent."""
    half = [mb for _, mb in samples[len(samples) // 2 :]]
    return round(100 * (max(half) - min(half)) / float(np.mean(half)), 2) if half else float('nan')


def report(args, phases, rss, starts, restart, node, sent_by_stream: Counter) -> int:
    sent, expected, observed, received = Counter(), Counter(), Counter(), Counter()
    fused = jumps = 0
    for stream, values in phases:
        sent.update(stream.sent)
        expected.update(stream.expected)
        for name in ('depth', 'color', 'pose'):
            received[name] += int(values[f'{name}_received'])
        fused += int(values['frames_fused'])
        jumps += int(values['time_jumps'])
        observed.update(
            {
                k[len('dropped_') :]: int(v)
                for k, v in values.items()
                if k.startswith('dropped_') and int(v)
            }
        )
    faults = {k: sent[k] for k in FAULTS if sent[k]}
    events = {k: sent[k] for k in EVENTS if sent[k]}
    causes = sorted(set(expected) | set(observed))
    drops = {c: {'observed': observed[c], 'from_faults': expected[c]} for c in causes}
    valid_lost = {c: observed[c] - expected[c] for c in causes if observed[c] != expected[c]}
    result = {
        'duration_s': args.duration_s,
        'rate_hz': args.rate_hz,
        'image': f'{args.width}x{args.height}',
        'valid_frames_sent': sent['valid frames'],
        'valid_frames_sent_while_completing': sent['valid frames while completing'],
        'frames_fused': fused,
        'messages_sent': dict(sent_by_stream),
        'messages_received': dict(received),
        'messages_lost': {k: sent_by_stream[k] - received[k] for k in sent_by_stream},
        'faults_injected': faults,
        'events': events,
        'drops_by_cause': drops,
        'drops_agree_with_faults': not valid_lost,
        'drops_not_explained_by_faults': valid_lost,
        'time_jumps_injected': sent['future_stamp'] + sent['loop_back'],
        'time_jumps_seen': jumps,
        'rss_mb_first_last_max': [rss[0][1], rss[-1][1], max(mb for _, mb in rss)],
        # per node process (the restart starts a new one): the last half of its samples
        'rss_last_half_variation_pct_per_process': [
            _variation_pct(rss[a:b]) for a, b in zip(starts, starts[1:] + [len(rss)])
        ],
        'rss_samples_s_mb': ' '.join(
            f'{t:.0f}:{mb:.0f}' for t, mb in rss[:: max(1, len(rss) // 30)]
        ),
        **restart,
        'node_alive': node.process.poll() is None,
        'tracebacks_in_log': node.log().count('Traceback'),
        'load_avg_1min': os.getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
