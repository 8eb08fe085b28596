"""
Fixtures of the ROS tests: an isolated loopback ROS environment and node subprocesses.

Every test run gets LOCALHOST discovery (no traffic leaves the machine), its own ROS_DOMAIN_ID
(runs side by side do not see each other), a temporary ROS_LOG_DIR (rcl logs to ~/.ros/log
otherwise) and the package's Fast DDS profile (Fast DDS needs a larger shared-memory segment
for large images, which otherwise fall back to UDP and get lost); the same environment is used
by this process (set before any ``rclpy.init``) and by the node processes it starts.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time

from graph_client import GraphClient
import numpy as np
import pytest

from revealnet_core.data.synthetic.trajectory import look_at

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if REPO not in sys.path:  # packages added after the editable install are found from the repo
    sys.path.insert(0, REPO)

READY_LINE = 'revealnet ready'


def ros_environment(log_dir: str, domain_id: int | None = None) -> dict[str, str]:
    """The ROS variables for one isolated run on loopback (see the module docstring)."""
    if domain_id is None:
        domain_id = random.Random(os.getpid() ^ time.time_ns()).randint(20, 99)
    python_path = os.environ.get('PYTHONPATH', '')
    return {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_LOG_DIR': log_dir,
        'FASTRTPS_DEFAULT_PROFILES_FILE': os.path.join(REPO, 'config', 'fastdds_shm.xml'),
        'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
        'PYTHONPATH': REPO + (os.pathsep + python_path if python_path else ''),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
        'OMP_NUM_THREADS': '2',
    }


@pytest.fixture(scope='session')
def ros_env(tmp_path_factory):
    """Set the isolated ROS environment in this process (before rclpy.init) and return it."""
    env = ros_environment(str(tmp_path_factory.mktemp('ros_log')))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    yield dict(os.environ)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


class NodeProcess:
    """A node started as a subprocess; its stdout+stderr go to ``log_path``."""

    def __init__(self, command: list[str], env: dict, log_path: str):
        self.command = command
        self.log_path = log_path
        self._log = open(log_path, 'wb')
        self.process = subprocess.Popen(
            command, env=env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )

    def log(self) -> str:
        with open(self.log_path, 'rb') as f:
            return f.read().decode(errors='replace')

    def wait_for_log(self, text: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log():
                return
            if self.process.poll() is not None:
                raise AssertionError(
                    f'node exited with {self.process.returncode} before '
                    f'logging {text!r}:\n{self.log()}'
                )
            time.sleep(0.1)
        raise AssertionError(f'node did not log {text!r} in {timeout_s} s:\n{self.log()}')

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGINT (the node shuts down cleanly), SIGKILL if it does not exit in time."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
        self._log.close()
        return self.process.returncode


def node_command(params: dict, executable: list[str] | None = None) -> list[str]:
    """``python -m revealnet_ros.node --ros-args -p name:=value ...``."""
    command = list(executable or [sys.executable, '-m', 'revealnet_ros.node'])
    command.append('--ros-args')
    for name, value in params.items():
        if isinstance(value, bool):
            text = 'true' if value else 'false'
        elif isinstance(value, str):
            text = json.dumps(value) if value == '' else value
        else:
            text = repr(value)
        command += ['-p', f'{name}:={text}']
    return command


# Small parameters shared by the node tests: tiny images, untrained network, reliable inputs,
# two fused network passes (the default 8 only cost time here).
TEST_NODE_PARAMS = {
    'pose_source': 'topic',  # the GraphClient publishes PoseStamped (test_consumer uses /tf)
    'untrained_model': True,
    'inference.augmentations': 2,
    'inference.score_threshold': 0.0,
    'inference.max_objects': 8,
    'input_qos_reliability': 'reliable',
    'input_qos_depth': 50,
    'queue_size': 50,
    'tsdf.voxel_size_m': 0.0469,
    'tsdf.max_depth_m': 5.0,
    'mesh_rate_hz': 0.0,
    'diagnostics_rate_hz': 4.0,
    'keyframes.min_translation_m': 0.1,
    'warn_throttle_s': 0.5,
}


@pytest.fixture(scope='session')
def node_params():
    """A copy of ``TEST_NODE_PARAMS`` to extend per test."""
    return dict(TEST_NODE_PARAMS)


@pytest.fixture(scope='session')
def start_node(ros_env, tmp_path_factory):
    """``start_node(params, name) -> NodeProcess`` once it is ready; all are stopped at the end."""
    started = []

    def start(
        params: dict,
        name: str = 'node',
        executable=None,
        env_extra=None,
        ready_timeout_s: float = 90.0,
    ) -> NodeProcess:
        log_path = str(tmp_path_factory.mktemp('node_logs') / f'{name}.log')
        env = dict(ros_env, **(env_extra or {}))
        node = NodeProcess(node_command(params, executable), env, log_path)
        started.append(node)
        node.wait_for_log(READY_LINE, ready_timeout_s)
        return node

    yield start
    for node in started:
        node.stop()


@pytest.fixture(scope='module')
def graph(ros_env):
    """A GraphClient talking to the node named ``revealnet``."""
    client = GraphClient()
    yield client
    client.close()


def scene_mesh():
    """A floor with a box (a 'cabinet') and a sphere on it; per-face colours."""
    import trimesh

    floor = trimesh.creation.box((3.0, 3.0, 0.05))
    floor.apply_translation((0.0, 0.0, -0.025))
    box = trimesh.creation.box((0.6, 0.5, 0.8))
    box.apply_translation((-0.4, 0.1, 0.4))
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    sphere.apply_translation((0.5, -0.2, 0.3))
    parts = [(floor, (120, 120, 120)), (box, (200, 60, 40)), (sphere, (40, 90, 220))]
    mesh = trimesh.util.concatenate([p for p, _ in parts])
    colors = np.concatenate([np.tile(np.array(c, np.uint8), (len(p.faces), 1)) for p, c in parts])
    return mesh, colors


@pytest.fixture(scope='session')
def scene_geometry():
    """``scene_mesh()``: the mesh of ``scene_frames`` (map frame, metres) and face colours."""
    return scene_mesh()


@pytest.fixture(scope='session')
def scene_frames():
    """Twelve 160x120 RGB-D views orbiting the scene: dicts of depth_m, color, K, T_world_cam."""
    from revealnet_core.data.synthetic.render import render_depth

    mesh, face_colors = scene_mesh()
    width, height = 160, 120
    K = np.array([[120.0, 0.0, 79.5], [0.0, 120.0, 59.5], [0.0, 0.0, 1.0]])
    frames = []
    for angle in np.linspace(0.0, np.pi, 12):
        eye = (2.2 * np.cos(angle), 2.2 * np.sin(angle), 1.4)
        T = look_at(eye, (0.0, 0.0, 0.3))
        depth_m, face = render_depth(mesh, K, T, height, width)
        color = np.zeros((height, width, 3), np.uint8)
        color[face >= 0] = face_colors[face[face >= 0]]
        frames.append({'depth_m': depth_m, 'color': color, 'K': K, 'T_world_cam': T})
    return frames
