"""
A planner's view of the node: poses only on /tf, CollisionObjects and detections out.

An independent rclpy node plays the synthetic scene of ``scene_frames`` the way a mobile
manipulator would: the camera pose exists only as the chain ``map -> odom -> base_link ->
camera_link -> camera_color_optical_frame`` (``odom`` drifting against ``map``, the camera
extrinsics on ``/tf_static``), the images are stamped in the optical frame. It calls
``~/complete`` twice (the shipped weights, one pass) and ``~/reset``, and checks what MoveIt and a
3D-detection consumer would receive.
"""

import time

from graph_client import GraphClient
import numpy as np
import pytest
from scipy.spatial import cKDTree
import trimesh

from msg_adapters import camera_info_from_intrinsics, image_from_array, image_from_depth_m
from msg_adapters.collision import ADD, meshes_from_collision_object, operation_of, REMOVE
from msg_adapters.detections import objects_from_detection3d_array
from msg_adapters.pose import quaternion_from_matrix

pytestmark = pytest.mark.slow

OPTICAL = 'camera_color_optical_frame'
STAMP0_NS = 1_700_000_000_000_000_000
STEP_NS = 100_000_000


def _T(translation=(0.0, 0.0, 0.0), yaw: float = 0.0, R=None) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) if R is None else R
    T[:3, 3] = translation
    return T


# camera_link -> optical frame: z forward, x right, y down (REP 103 / REP 105)
T_LINK_OPTICAL = _T(R=np.array([[0, 0, 1.0], [-1.0, 0, 0], [0, -1.0, 0]]))
T_BASE_LINK = _T((0.2, 0.0, 1.1))  # camera_link on the robot's mast


def _drift(i: int) -> np.ndarray:
    """T_map_odom of frame ``i``: odometry drifting (2 cm and 0.3 degrees per frame)."""
    return _T((0.02 * i, -0.01 * i, 0.0), yaw=np.deg2rad(0.3 * i))


class TFPlayer(GraphClient):
    """
    The robot side: a GraphClient (images, camera info, services, /diagnostics) that also
    publishes /tf and /tf_static and records what MoveIt and a detection consumer receive.
    """

    def __init__(self):
        from moveit_msgs.msg import CollisionObject
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from tf2_msgs.msg import TFMessage
        from vision_msgs.msg import Detection3DArray, LabelInfo

        super().__init__()
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        static = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.publishers['tf'] = self.node.create_publisher(TFMessage, '/tf', reliable)
        self.publishers['tf_static'] = self.node.create_publisher(TFMessage, '/tf_static', static)
        self.TFMessage = TFMessage
        for key, msg_type, topic, qos in (
            ('collision', CollisionObject, '/collision_object', reliable),
            ('detections', Detection3DArray, '/revealnet/detections', latched),
            ('label_info', LabelInfo, '/revealnet/label_info', latched),
        ):
            self.received[key] = []
            self.node.create_subscription(msg_type, topic, self._recorder(key), qos)

    def fused(self) -> int:
        values = self.diagnostics()
        return int(values['frames_fused']) if values else 0

    def transform(self, parent: str, child: str, T: np.ndarray, stamp_ns: int):
        from geometry_msgs.msg import TransformStamped

        from msg_adapters.types import stamp_from_ns

        msg = TransformStamped()
        msg.header.frame_id, msg.child_frame_id = parent, child
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_from_ns(stamp_ns)
        t, q = msg.transform.translation, msg.transform.rotation
        t.x, t.y, t.z = (float(v) for v in T[:3, 3])
        q.x, q.y, q.z, q.w = (float(v) for v in quaternion_from_matrix(T[:3, :3]))
        return msg


@pytest.fixture(scope='module')
def robot(start_node, ros_env):
    node = start_node(
        {
            'pose_source': 'tf',
            'world_frame': 'map',
            'inference.augmentations': 1,
            'inference.score_threshold': 0.5,
            'tsdf.max_depth_m': 5.0,
            'input_qos_reliability': 'reliable',
            'input_qos_depth': 50,
            'queue_size': 50,
            'keyframes.min_translation_m': 0.1,
            'mesh_rate_hz': 0.0,
        },
        name='consumer',
    )
    player = TFPlayer()
    yield player, node
    player.close()
    node.stop()


def _hidden_surface(mesh: trimesh.Trimesh, frames, n: int = 3000) -> np.ndarray:
    """Points of ``mesh``'s surface (metres, map) that no camera of ``frames`` saw."""
    points, _ = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    seen = np.zeros(len(points), bool)
    for frame in frames:
        T_cam_world = np.linalg.inv(frame['T_world_cam'])
        p = points @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        z = p[:, 2]
        uv = (p @ frame['K'].T)[:, :2] / np.maximum(z, 1e-9)[:, None]
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        height, width = frame['depth_m'].shape
        inside = (z > 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        depth = np.zeros(len(points))
        depth[inside] = frame['depth_m'][v[inside], u[inside]]
        seen |= inside & (np.abs(depth - z) < 0.03)
    return points[~seen]


def _mount_camera(player: TFPlayer) -> None:
    """Wait for the node's subscriptions and latch the camera extrinsics on /tf_static."""
    player.wait_for(
        lambda: all(
            player.publishers[k].get_subscription_count() > 0
            for k in ('tf', 'tf_static', 'color', 'depth', 'color_info')
        ),
        30,
        'the node to subscribe',
    )
    player.publishers['tf_static'].publish(
        player.TFMessage(
            transforms=[
                player.transform('base_link', 'camera_link', T_BASE_LINK, STAMP0_NS),
                player.transform('camera_link', OPTICAL, T_LINK_OPTICAL, STAMP0_NS),
            ]
        )
    )


def _wait_for_operations(player: TFPlayer, operation, n: int, what: str) -> list:
    """The CollisionObjects of ``operation`` received, once there are at least ``n`` (one per
    object: the node publishes them one after another)."""
    return player.wait_for(
        lambda: (
            (found := [m for m in player.messages('collision') if operation_of(m) == operation])
            and len(found) >= n
            and found
        ),
        30,
        f'{n} {what}',
    )


def test_poses_from_tf_give_collision_objects_for_moveit(robot, scene_frames, scene_geometry):
    player, node = robot
    _mount_camera(player)
    T_base_optical = T_BASE_LINK @ T_LINK_OPTICAL
    K = scene_frames[0]['K']
    height, width = scene_frames[0]['depth_m'].shape
    for i, frame in enumerate(scene_frames):
        stamp = STAMP0_NS + i * STEP_NS
        T_map_odom = _drift(i)
        T_odom_base = (
            np.linalg.inv(T_map_odom) @ frame['T_world_cam'] @ np.linalg.inv(T_base_optical)
        )
        player.publishers['tf'].publish(
            player.TFMessage(
                transforms=[
                    player.transform('map', 'odom', T_map_odom, stamp),
                    player.transform('odom', 'base_link', T_odom_base, stamp),
                ]
            )
        )
        info = camera_info_from_intrinsics(K, width, height, frame_id=OPTICAL, stamp_ns=stamp)
        player.publishers['color_info'].publish(info)
        player.publishers['color'].publish(
            image_from_array(frame['color'], 'rgb8', OPTICAL, stamp)
        )
        player.publishers['depth'].publish(
            image_from_depth_m(frame['depth_m'], '16UC1', OPTICAL, stamp)
        )
        time.sleep(0.05)
    player.wait_for(lambda: player.fused() == len(scene_frames), 30, 'every frame fused')

    first, _ = player.call('complete', timeout_s=120)
    assert first.success, first.message
    detections = player.wait_for(lambda: player.messages('detections'), 30, 'a Detection3DArray')[
        -1
    ]
    listed = objects_from_detection3d_array(detections)
    # one CollisionObject per detection
    adds = _wait_for_operations(
        player, ADD, len(listed), f'CollisionObjects (ADD) after {first.message[:300]}'
    )
    ids = sorted(int(m.id.split('/')[1]) for m in adds)
    assert ids and all(m.id.startswith('revealnet/') for m in adds)
    assert all(m.header.frame_id == 'map' for m in adds)
    newest_stamp = STAMP0_NS + (len(scene_frames) - 1) * STEP_NS
    stamp_of = detections.header.stamp
    assert stamp_of.sec * 10**9 + stamp_of.nanosec == newest_stamp  # the data's time, not now()
    assert sorted(d['id'] for d in listed) == ids  # the detections are the collision objects
    assert player.messages('label_info')[-1].class_map  # class names latched

    # the completed mesh covers the hidden side of at least one scene object
    mesh, _ = scene_geometry
    parts = mesh.split(only_watertight=False)
    objects = [p for p in parts if p.bounds[1][2] > 0.1]  # the box and the sphere, not the floor
    best = 0.0
    for message in adds:
        vertices, triangles = meshes_from_collision_object(message)[0]
        collision = trimesh.Trimesh(vertices, triangles, process=False)
        assert collision.is_watertight
        for part in objects:
            hidden = _hidden_surface(part, scene_frames)
            if len(hidden) < 50:
                continue
            surface, _ = trimesh.sample.sample_surface_even(collision, 20000, seed=0)
            near, _ = cKDTree(surface).query(hidden)
            covered = collision.contains(hidden) | (near < 0.05)  # inside, or within 5 cm
            if collision.volume <= 3.0 * part.bounding_box.volume:  # the object, not the room
                best = max(best, float(np.mean(covered)))
    assert best >= 0.8, f'best hidden-surface coverage {best:.2f}'

    count = len(player.messages('collision'))
    second, _ = player.call('complete', timeout_s=120)
    assert second.success, second.message
    player.wait_for(
        lambda: len(player.messages('collision')) >= count + len(ids), 30, 'the second ADDs'
    )
    again = player.messages('collision')[count:]
    assert sorted(int(m.id.split('/')[1]) for m in again if operation_of(m) == ADD) == ids

    reset, _ = player.call('reset')
    assert reset.success
    removes = _wait_for_operations(player, REMOVE, len(ids), 'REMOVEs after ~/reset')
    assert sorted(int(m.id.split('/')[1]) for m in removes) == ids
    assert 'Traceback' not in node.log()


def test_bad_tf_is_counted_and_nothing_is_fused_wrongly(robot, scene_frames):
    player, node = robot
    _mount_camera(player)  # also when this test runs alone
    frame = scene_frames[3]
    K = frame['K']
    height, width = frame['depth_m'].shape
    T_base_optical = T_BASE_LINK @ T_LINK_OPTICAL
    stamp = STAMP0_NS + 10**12  # after the first test's stream (a jump forward is no jump back)
    before = player.wait_for(lambda: player.diagnostics(), 10, 'diagnostics')

    def publish_frame(stamp_ns: int, frame_id: str = OPTICAL) -> None:
        T_odom_base = frame['T_world_cam'] @ np.linalg.inv(T_base_optical)
        player.publishers['tf'].publish(
            player.TFMessage(
                transforms=[
                    player.transform('map', 'odom', np.eye(4), stamp_ns),
                    player.transform('odom', 'base_link', T_odom_base, stamp_ns),
                ]
            )
        )
        player.publishers['color_info'].publish(
            camera_info_from_intrinsics(K, width, height, frame_id=frame_id, stamp_ns=stamp_ns)
        )
        depth = image_from_depth_m(frame['depth_m'], '16UC1', frame_id, stamp_ns)
        player.publishers['depth'].publish(depth)

    # colour streamed, then stalls: each depth frame waits for colour (0.2 s of stream time);
    # a later frame's pose ends the wait, and once the input goes quiet the node resolves the
    # last ones (stream_idle_flush_s)
    player.publishers['color'].publish(
        image_from_array(frame['color'], 'rgb8', OPTICAL, stamp - STEP_NS)
    )
    player.wait_for(
        lambda: int(player.diagnostics()['color_received']) > int(before['color_received']),
        10,
        'the colour image',
    )
    for k in range(2):
        publish_frame(stamp + k * STEP_NS)  # the tree: map -> odom -> base_link -> ... optical
    bad_stamp = stamp + STEP_NS + STEP_NS // 2
    nan = player.transform('odom', 'base_link', np.eye(4), bad_stamp)
    nan.transform.rotation.x = float('nan')
    zero = player.transform('odom', 'base_link', np.eye(4), bad_stamp)
    q = zero.transform.rotation
    q.x = q.y = q.z = q.w = 0.0
    loop = player.transform(OPTICAL, 'map', np.eye(4), bad_stamp)  # map its own ancestor
    player.publishers['tf'].publish(player.TFMessage(transforms=[nan, zero, loop]))
    publish_frame(stamp + 2 * STEP_NS, frame_id='camera_without_extrinsic')  # not in the tree
    for k in range(3, 6):
        publish_frame(stamp + k * STEP_NS)  # good frames go on fusing
    values = player.wait_for(
        lambda: (
            (v := player.diagnostics())
            and int(v['frames_fused']) >= int(before['frames_fused']) + 5
            and v
        ),
        30,
        'the good frames fused',
    )
    assert int(values['dropped_bad_transform']) - int(before['dropped_bad_transform']) == 3
    assert int(values['dropped_no_transform']) - int(before['dropped_no_transform']) == 1
    assert node.alive() and 'Traceback' not in node.log()
    log = node.log()
    assert log.count('bad_transform: ') == 1  # one warning per cause (throttled)
    assert 'camera_without_extrinsic' in log
