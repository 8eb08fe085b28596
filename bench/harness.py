"""
What the live-node benchmarks share: a synthetic room rendered from a turning camera, an
isolated loopback ROS environment, the node as a subprocess, and /proc readings (RSS, CPU).
"""

import os
import random
import subprocess
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from revealnet_core.data.synthetic.trajectory import look_at  # noqa: E402

READY_LINE = b'revealnet ready'


def add_stream_arguments(parser, duration_s: float) -> None:
    """The streamed camera's options: duration, rate, image size and views per turn."""
    parser.add_argument('--duration-s', type=float, default=duration_s)
    parser.add_argument('--rate-hz', type=float, default=30.0)
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--views', type=int, default=150, help='views in one camera turn')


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


def ros_environment(log_dir: str) -> dict[str, str]:
    """This process's environment plus an isolated loopback ROS setup (own domain, log dir)."""
    return dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        ROS_DOMAIN_ID=str(random.randint(20, 99)),
        ROS_LOG_DIR=log_dir,
        FASTRTPS_DEFAULT_PROFILES_FILE=os.path.join(REPO, 'config', 'fastdds_shm.xml'),
        RMW_IMPLEMENTATION='rmw_fastrtps_cpp',
        PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''),
        PYTHONUNBUFFERED='1',
    )


def use_environment(env: dict[str, str]) -> None:
    """Set the ROS variables of ``env`` in this process (before ``rclpy.init``)."""
    for key in (
        'ROS_AUTOMATIC_DISCOVERY_RANGE',
        'ROS_DOMAIN_ID',
        'ROS_LOG_DIR',
        'FASTRTPS_DEFAULT_PROFILES_FILE',
        'RMW_IMPLEMENTATION',
    ):
        os.environ[key] = env[key]


def node_command(params: dict) -> list[str]:
    """``python -m revealnet_ros.node --ros-args -p name:=value ...``."""
    command = [sys.executable, '-m', 'revealnet_ros.node', '--ros-args']
    for name, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        command += ['-p', f'{name}:={text}']
    return command


def wait_ready(
    node: subprocess.Popen, node_log: str, timeout_s: float = 120.0, offset: int = 0
) -> None:
    """
    Wait until the node logged that it is ready (after byte ``offset`` of its log: a restarted
    node appends to the same log); SystemExit with its log if it is not.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        with open(node_log, 'rb') as f:
            f.seek(offset)
            if READY_LINE in f.read():
                return
        if node.poll() is not None or time.monotonic() > deadline:
            with open(node_log, errors='replace') as f:
                print(f.read())
            raise SystemExit('the node did not start')
        time.sleep(0.1)


class CameraStream:
    """
    The streamed camera of the live-node benchmarks on an rclpy node: colour (rgb8), depth
    (16UC1), camera info and PoseStamped publishers with sensor-data QoS, and every view's
    messages built once; :meth:`publish` sends one view stamped now.
    """

    def __init__(self, client, views, width: int, height: int):
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        from msg_adapters import camera_info_from_intrinsics, image_from_array, image_from_depth_m

        qos = qos_profile_sensor_data
        self.client = client
        self.views = views
        self.pubs = {
            'color': client.create_publisher(Image, 'color/image', qos),
            'depth': client.create_publisher(Image, 'depth/image', qos),
            'info': client.create_publisher(CameraInfo, 'color/camera_info', qos),
            'pose': client.create_publisher(PoseStamped, 'pose', qos),
        }
        self.depth = [image_from_depth_m(d, '16UC1', 'camera') for d, _, _, _ in views]
        self.color = [image_from_array(c, 'rgb8', 'camera') for _, c, _, _ in views]
        self.info = camera_info_from_intrinsics(views[0][2], width, height, frame_id='camera')

    def wait_for_subscribers(self) -> None:
        while any(p.get_subscription_count() == 0 for p in self.pubs.values()):
            time.sleep(0.05)

    def publish(self, k: int) -> None:
        """View ``k``: camera info, pose (``map``), colour and depth, stamped with the clock."""
        from msg_adapters import pose_stamped_from_matrix

        stamp = self.client.get_clock().now().to_msg()
        pose = pose_stamped_from_matrix(self.views[k][3], 'map')
        for msg in (self.info, pose, self.color[k], self.depth[k]):
            msg.header.stamp = stamp
        self.pubs['info'].publish(self.info)
        self.pubs['pose'].publish(pose)
        self.pubs['color'].publish(self.color[k])
        self.pubs['depth'].publish(self.depth[k])


def listen_to_diagnostics(client, latest: dict) -> None:
    """Keep the newest revealnet status of /diagnostics in ``latest['values']`` (key: value)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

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


def wait_until_stable(read, stable_s: float, poll_s: float = 0.2) -> None:
    """Return once ``read()`` has not changed for ``stable_s`` seconds (a queue drained)."""
    previous, stable_since = None, time.monotonic()
    while time.monotonic() - stable_since < stable_s:
        counted = read()
        if counted != previous:
            previous, stable_since = counted, time.monotonic()
        time.sleep(poll_s)
