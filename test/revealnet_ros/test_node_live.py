"""
The node's live completion: ``complete_rate_hz`` > 0 with ``periodic_completion: live``.

A ``revealnet`` subprocess (seeded untrained network) takes the first half of the orbit of
``scene_frames``, then nothing, then the second half. Checks that the periodic completions
publish Detection3DArray and CollisionObject updates while frames are fused, that none is
published while nothing new is fused, that every frame is fused although completions run, and
that an object's id is the same in the detections and the planning scene.
"""

import time

from graph_client import GraphClient
import pytest

from msg_adapters.collision import ADD, operation_of, REMOVE
from msg_adapters.detections import objects_from_detection3d_array

pytestmark = pytest.mark.slow

STAMP0_NS = 1_000_000_000_000
STEP_NS = 100_000_000


class LiveClient(GraphClient):
    """A GraphClient that also records ``~/detections`` and ``/collision_object``."""

    def __init__(self):
        from moveit_msgs.msg import CollisionObject
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from vision_msgs.msg import Detection3DArray

        super().__init__()
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for key, msg_type, topic in (
            ('collision', CollisionObject, '/collision_object'),
            ('detections', Detection3DArray, '/revealnet/detections'),
        ):
            self.received[key] = []
            self.node.create_subscription(msg_type, topic, self._recorder(key), reliable)


@pytest.fixture(scope='module')
def live(start_node, node_params, ros_env):
    node = start_node(
        dict(
            node_params,
            complete_rate_hz=4.0,
            periodic_completion='live',
            **{'inference.augmentations': 1, 'live.tile_m': 0.5},
        ),
        name='live',
    )
    client = LiveClient()
    yield client, node
    client.close()
    node.stop()


def _publish(client, frames, first: int) -> None:
    for i, frame in enumerate(frames):
        client.publish_frame(frame, STAMP0_NS + (first + i) * STEP_NS)
        time.sleep(0.05)


def test_live_completion_follows_the_scan(live, scene_frames):
    client, node = live
    client.wait_for_subscribers()
    half = len(scene_frames) // 2
    _publish(client, scene_frames[:half], 0)
    client.wait_for_diagnostics(lambda v: int(v['frames_fused']) >= half, 60, 'the first half')
    first = client.wait_for(
        lambda: [m for m in client.messages('detections') if m.detections], 30, 'detections'
    )[-1]
    # every object of the detections is in the planning scene under the same id
    ids = {f'revealnet/{o["id"]}' for o in objects_from_detection3d_array(first)}
    client.wait_for(
        lambda: ids <= {m.id for m in client.messages('collision') if operation_of(m) == ADD},
        10,
        'a CollisionObject ADD per detection',
    )
    # nothing new fused: the periodic completions run but publish nothing
    done = int(client.diagnostics()['completions'])
    client.wait_for_diagnostics(lambda v: int(v['completions']) >= done + 2, 20, 'completions')
    client.clear('detections')
    client.clear('collision')
    idle = int(client.diagnostics()['completions'])
    client.wait_for_diagnostics(lambda v: int(v['completions']) >= idle + 3, 20, 'completions')
    assert client.messages('detections') == [] and client.messages('collision') == []
    # the second half of the orbit: new updates, and no frame lost to the completions
    _publish(client, scene_frames[half:], half)
    values = client.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) >= len(scene_frames), 60, 'every frame fused'
    )
    client.wait_for(lambda: client.messages('detections'), 30, 'detections after the scan')
    assert int(values['depth_received']) == int(values['frames_fused']) == len(scene_frames)
    assert int(values['frames_dropped']) == 0
    for message in client.messages('collision'):
        assert operation_of(message) in (ADD, REMOVE)
    log = node.log()
    assert 'Traceback' not in log and 'rror' not in log, log
