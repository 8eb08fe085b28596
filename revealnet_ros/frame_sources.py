r"""
Frame sources: a recording as :class:`~revealnet_core.pipeline.Frame`\ s for one
:class:`~revealnet_ros.replayer.Replayer`.

:class:`BagFrames` (rosbag2 MCAP / sqlite3, ROS 1): the bag's messages on the selected topics
(:func:`~revealnet_ros.replay_topics.select_topics`) are deserialised, paired by header stamp
(the replayer's synchroniser and tf stage) and decoded. :class:`SensFrames` (ScanNet ``.sens``):
the scan's frames streamed with their poses and depth intrinsics. Both have the same interface:
``start(replayer)``, ``frames(replayer, bar)`` (a generator; damage ends it with ``error``),
``finish``, ``what_was_read``, ``run_info``, ``close``, and ``unit`` / ``total`` /
``expect_color`` for the run.
"""

import logging
import os

from revealnet_core.pipeline import Frame
from revealnet_ros.bag_io import BagReadError, open_bag
from revealnet_ros.replay_config import ReplayConfig
from revealnet_ros.replay_topics import select_topics
from revealnet_ros.replayer import Replayer

log = logging.getLogger('revealnet.replay')


class BagFrames:
    """
    The frame source of a bag (rosbag2 or ROS 1): messages -> :class:`Replayer` (synchroniser,
    tf poses) -> decoded frames. Damage while reading ends the stream with ``error``.
    """

    unit = 'msg'

    def __init__(self, path: str, config: ReplayConfig):
        self.path = path
        self.config = config
        self.source = open_bag(path)
        if getattr(self.source, 'fallback_reason', None):
            log.warning('%s: %s; scanning the file(s) directly', path, self.source.fallback_reason)
        try:
            self.roles = select_topics(self.source.topics, config)
            self.topic_role = {topic: role for role, topic in self.roles.items() if topic}
            self.msgtypes = {t.name: t.msgtype for t in self.source.topics}
            unusable = {
                t: why for t, why in self.source.type_errors.items() if t in self.topic_role
            }
            if unusable:
                raise BagReadError(
                    f'{path}: cannot read the message types of '
                    + '; '.join(f'{t} ({self.msgtypes[t]}): {why}' for t, why in unusable.items())
                )
        except BaseException:
            self.source.close()
            raise
        counts = {t.name: t.count for t in self.source.topics}
        self.total = (
            sum(counts[t] or 0 for t in self.topic_role)
            if all(counts[t] is not None for t in self.topic_role)
            else None
        )
        self.expect_color = self.roles['color'] is not None
        self.error = None
        self.read = 0
        self.synced = 0

    def start(self, replayer: Replayer) -> None:
        replayer.pose_source = 'topic' if self.roles['pose'] else 'tf'
        replayer.pose_type = self.msgtypes[self.roles['pose']] if self.roles['pose'] else None

    def frames(self, replayer: Replayer, bar):
        """The decoded frames, in stream order (the waiting ones flushed at the end)."""
        messages = self.source.messages(list(self.topic_role))
        while True:
            try:
                item = next(messages)
            except StopIteration:
                break
            except Exception as err:  # damaged storage: keep what was read
                self.error = (
                    f'{self.path}: {err if isinstance(err, BagReadError) else repr(err)}'
                    f'; read {self.read} messages and fused '
                    f'{replayer.session.frames_fused} frames before the damage'
                )
                log.error('%s', self.error)
                break
            self.read += 1
            bar.update(1)
            topic, _, raw = item
            try:
                msg = self.source.deserialize(raw, self.msgtypes[topic])
            except Exception:  # noqa: BLE001 - a damaged message: counted, the next one read
                replayer.counts['undecodable messages'] += 1
                continue
            yield from self._decoded(replayer, replayer.add(self.topic_role[topic], msg))
        yield from self._decoded(replayer, replayer.flush())

    def _decoded(self, replayer: Replayer, synced_frames):
        for synced in synced_frames:
            self.synced += 1
            if (self.synced - 1) % self.config.frame_step:
                replayer.counts['frames skipped (frame step)'] += 1
                continue
            frame = replayer.frame(synced)
            if frame is not None:
                yield frame

    def finish(self, replayer: Replayer) -> None:
        replayer.counts['messages read'] = self.read

    def what_was_read(self) -> str:
        return f'read {self.read} messages'

    def run_info(self, replayer: Replayer) -> dict:
        return {
            'bag': os.path.abspath(self.path),
            'reader': self.source.method,
            'topics': self.roles,
            'pose_source': replayer.pose_source,
        }

    def close(self) -> None:
        self.source.close()


class SensFrames:
    """
    The frame source of a ScanNet ``.sens`` scan: its frames streamed one at a time
    (:func:`revealnet_core.data.scannet.iter_sens_frames`, every ``frame_step``-th), with the
    scan's poses and depth intrinsics; colour resized to the depth resolution (ScanNet's colour
    and depth are registered up to that approximation, as in ``scene_from_scannet``). A frame
    that does not decode is dropped and counted; truncation ends the stream with ``error``.
    """

    unit = 'frame'
    expect_color = True

    def __init__(self, path: str, config: ReplayConfig):
        from revealnet_core.data.scannet import read_sens_header

        self.path = path
        self.config = config
        self.header = read_sens_header(path)  # ValueError naming the file: wrong version, ...
        self.total = -(-self.header.num_frames // config.frame_step)
        self.error = None
        self.read = 0

    def start(self, replayer: Replayer) -> None:
        replayer.pose_source = 'sens'
        replayer.world_frame = replayer.world_frame or 'world'

    def frames(self, replayer: Replayer, bar):
        import cv2
        import numpy as np

        from revealnet_core.data.scannet import iter_sens_frames, orthonormalised, sens_drop_cause
        from revealnet_core.geometry.camera_model import CameraModel

        h = self.header
        camera = CameraModel(h.K_depth, np.zeros(5), 'plumb_bob', h.depth_width, h.depth_height)
        session = replayer.session
        frames = iter_sens_frames(self.path, self.config.frame_step)
        while True:
            try:
                _, sens = next(frames)
            except StopIteration:
                break
            except ValueError as err:  # truncated or corrupt past this point
                self.error = (
                    f'{err}; read {self.read} frames and fused {session.frames_fused} frames '
                    'before the damage'
                )
                log.error('%s', self.error)
                break
            self.read += 1
            bar.update(1)
            session.received('depth')
            session.received('color')
            if sens.T_world_cam is None:
                session.drop('bad_pose', f'frame {sens.index}: invalid pose (-inf) in the scan')
                continue
            T_world_cam = sens.T_world_cam.copy()
            T_world_cam[:3, :3] = orthonormalised(T_world_cam[:3, :3])  # float32 rounding
            try:
                depth_m = sens.depth_m(h)
            except ValueError as err:
                session.drop(sens_drop_cause(err), f'depth: {err}')
                continue
            rgb = None
            try:
                rgb = sens.color_rgb(h)
                if rgb.shape[:2] != depth_m.shape:
                    rgb = cv2.resize(rgb, depth_m.shape[::-1], interpolation=cv2.INTER_AREA)
            except ValueError as err:
                session.drop(sens_drop_cause(err), f'colour: {err}; fusing depth only')
            # .sens timestamps are microseconds; scans without them get 30 Hz stamps
            stamp_ns = sens.timestamp_depth * 1000 or sens.index * 33_333_333
            yield Frame(stamp_ns, depth_m, T_world_cam, camera, color_rgb=rgb)

    def finish(self, replayer: Replayer) -> None:
        replayer.counts['sens frames read'] = self.read

    def what_was_read(self) -> str:
        return f'read {self.read} frames'

    def run_info(self, replayer: Replayer) -> dict:
        h = self.header
        return {
            'sens': os.path.abspath(self.path),
            'reader': f'.sens version {h.version} ({h.sensor_name})',
            'frame_step': self.config.frame_step,
            'frames_in_scan': h.num_frames,
            'pose_source': 'sens',
        }

    def close(self) -> None:
        pass


def is_sens(path: str) -> bool:
    """Whether ``path`` is a ScanNet ``.sens`` file (by its name)."""
    return os.path.isfile(path) and path.lower().endswith('.sens')


def open_frame_source(path: str, config: ReplayConfig) -> BagFrames | SensFrames:
    """The frame source of a recording: ``.sens`` scans by name, bags otherwise."""
    return SensFrames(path, config) if is_sens(path) else BagFrames(path, config)
