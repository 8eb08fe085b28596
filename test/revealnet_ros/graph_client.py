"""A test-side rclpy node: publishes the node's inputs, records its outputs, calls its services."""

import os
import threading
import time


class GraphClient:
    """
    A test-side node: publishes the node's inputs, records its outputs, calls its services.

    Spins its own executor in a background thread; every wait has a timeout.
    """

    def __init__(self, node_name: str = 'revealnet'):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import Marker, MarkerArray

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f'revealnet_test_{os.getpid()}', context=self.context)
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        pub = self.node.create_publisher
        self.publishers = {
            'color': pub(Image, 'color/image', reliable),
            'depth': pub(Image, 'depth/image', reliable),
            'color_info': pub(CameraInfo, 'color/camera_info', reliable),
            'depth_info': pub(CameraInfo, 'depth/camera_info', reliable),
            'pose': pub(PoseStamped, 'pose', reliable),
        }
        self._lock = threading.Lock()
        self.received = {'markers': [], 'points': [], 'mesh': [], 'diagnostics': []}
        prefix = f'/{node_name}'
        for key, msg_type, topic, qos in (
            ('markers', MarkerArray, f'{prefix}/objects/markers', latched),
            ('points', PointCloud2, f'{prefix}/objects/points', latched),
            ('mesh', Marker, f'{prefix}/scene/mesh', latched),
            ('diagnostics', DiagnosticArray, '/diagnostics', reliable),
        ):
            self.node.create_subscription(msg_type, topic, self._recorder(key), qos)
        self.clients = {
            name: self.node.create_client(Trigger, f'{prefix}/{name}')
            for name in ('complete', 'reset', 'save')
        }
        self._trigger_request = Trigger.Request
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def _recorder(self, key):
        def record(msg):
            with self._lock:
                self.received[key].append(msg)

        return record

    def messages(self, key: str) -> list:
        with self._lock:
            return list(self.received[key])

    def clear(self, key: str) -> None:
        with self._lock:
            self.received[key].clear()

    def wait_for(self, predicate, timeout_s: float = 20.0, what: str = 'condition'):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.05)
        raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')

    def wait_for_subscribers(self, timeout_s: float = 20.0) -> None:
        for name in ('depth', 'color', 'pose', 'color_info', 'depth_info'):
            pub = self.publishers[name]
            self.wait_for(
                lambda p=pub: p.get_subscription_count() > 0,
                timeout_s,
                f'a subscriber on {pub.topic_name}',
            )

    def call(self, service: str, timeout_s: float = 30.0):
        """Call a Trigger service of the node; returns ``(response, seconds)``."""
        client = self.clients[service]
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise AssertionError(f'service {client.srv_name} not available')
        t0 = time.monotonic()
        future = client.call_async(self._trigger_request())
        self.wait_for(future.done, timeout_s, f'a response of {client.srv_name}')
        return future.result(), time.monotonic() - t0

    def diagnostics(self, after_s: float | None = None) -> dict[str, str]:
        """KeyValues of the newest revealnet status on /diagnostics."""
        for array in reversed(self.messages('diagnostics')):
            for status in array.status:
                if status.name.startswith('revealnet'):
                    return {kv.key: kv.value for kv in status.values}
        return {}

    def wait_for_diagnostics(self, predicate, timeout_s: float = 20.0, what='diagnostics'):
        """Wait until the newest diagnostics satisfy ``predicate(values)``; return them."""

        def check():
            values = self.diagnostics()
            return values if values and predicate(values) else None

        return self.wait_for(check, timeout_s, what)

    def publish(self, key: str, msg) -> None:
        self.publishers[key].publish(msg)

    def publish_frame(
        self,
        frame: dict,
        stamp_ns: int,
        frame_id: str = 'map',
        with_color: bool = True,
        info_keys=('color_info',),
    ) -> None:
        """Publish one frame of ``scene_frames``: camera info, pose, colour, depth (16UC1)."""
        from msg_adapters import (
            camera_info_from_intrinsics,
            image_from_array,
            image_from_depth_m,
            pose_stamped_from_matrix,
        )

        height, width = frame['depth_m'].shape
        for key in info_keys:
            self.publish(
                key,
                camera_info_from_intrinsics(
                    frame['K'], width, height, frame_id='camera', stamp_ns=stamp_ns
                ),
            )
        self.publish('pose', pose_stamped_from_matrix(frame['T_world_cam'], frame_id, stamp_ns))
        if with_color:
            self.publish('color', image_from_array(frame['color'], 'rgb8', 'camera', stamp_ns))
        self.publish('depth', image_from_depth_m(frame['depth_m'], '16UC1', 'camera', stamp_ns))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(5.0)
