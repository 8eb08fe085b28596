"""
Compressed-image benchmark: decode ms per frame, and replay frames/s of a compressed recording.

1. Decode: a 640 x 480 colour frame as image_transport's ``compressed`` JPEG (quality 95,
   ``'rgb8; jpeg compressed bgr8'``) and a 640 x 480 depth frame as ``compressedDepth`` PNG
   (``'16UC1; compressedDepth png'``, and the ``32FC1`` inverse-depth variant), decoded with
   ``msg_adapters.compressed`` (header check, ``cv2.imdecode``, channel order / units); the
   median of ``--repeats`` decodes over the recording's frames. Plain ``cv2.imdecode`` of the
   same bytes is printed beside it.
2. Replay: a 30 Hz recording it writes itself (``--frames`` frames, MCAP, or ROS 1 with
   ``--format ros1``): JPEG colour, compressedDepth 16UC1 depth (PNG level ``--png-level``),
   CameraInfo and PoseStamped per frame, rendered from a synthetic room (``bench/harness.py``,
   ``--views`` distinct views looped, with sensor noise on depth and colour so that every frame
   compresses differently). It is replayed with ``revealnet_ros.replay.run_replay`` (untrained
   network, one pass); frames/s counts reading, deserialising, decoding and fusing
   (``stream_seconds`` of the run), not the completion at the end. Faster than real time means
   above 30 frames/s.

    .venv/bin/python bench/decode.py [--frames 300] [--views 30] [--format mcap|ros1]

The last line printed is ``replay_compressed_fps: <number>``.
"""

import argparse
import dataclasses
import os
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from harness import render_views  # noqa: E402

from msg_adapters.camera_info import camera_info_from_intrinsics  # noqa: E402
from msg_adapters.compressed import (  # noqa: E402
    compressed_depth_from_depth_m,
    compressed_from_rgb,
    depth_m_from_compressed,
    rgb_from_compressed,
)
from msg_adapters.pose import pose_stamped_from_matrix  # noqa: E402
from msg_adapters.types import rosbags_types  # noqa: E402

WIDTH, HEIGHT, RATE_HZ = 640, 480, 30.0
TOPICS = {
    'info': ('/camera/color/camera_info', 'sensor_msgs/msg/CameraInfo'),
    'pose': ('/camera/pose', 'geometry_msgs/msg/PoseStamped'),
    'color': ('/camera/color/image_raw/compressed', 'sensor_msgs/msg/CompressedImage'),
    'depth': (
        '/camera/aligned_depth_to_color/image_raw/compressedDepth',
        'sensor_msgs/msg/CompressedImage',
    ),
}


def noisy_frames(views, n: int, seed: int = 0):
    """``n`` frames looping over ``views``: depth with z^2-growing noise (mm), colour noise."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        depth_m, rgb, K, T = views[i % len(views)]
        noise = rng.normal(0.0, 1.0, depth_m.shape).astype(np.float32) * (0.0012 * depth_m**2)
        depth = np.where(depth_m > 0, depth_m + noise, 0.0).astype(np.float32)
        colour = np.clip(rgb + rng.normal(0.0, 3.0, rgb.shape), 0, 255).astype(np.uint8)
        yield i, depth, colour, K, T


def frame_messages(types, i, depth_m, rgb, K, T, png_level: int):
    stamp = 1_700_000_000_000_000_000 + int(round(i * 1e9 / RATE_HZ))
    cam = 'camera_color_optical_frame'
    return stamp, {
        'info': camera_info_from_intrinsics(
            K, WIDTH, HEIGHT, frame_id=cam, stamp_ns=stamp, types=types
        ),
        'pose': pose_stamped_from_matrix(T, 'map', stamp, types=types),
        'color': compressed_from_rgb(rgb, 'jpeg', cam, stamp, jpeg_quality=95, types=types),
        'depth': compressed_depth_from_depth_m(
            depth_m, '16UC1', cam, stamp, png_level=png_level, types=types
        ),
    }


class Rosbag2Out:
    def __init__(self, path):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.types = rosbags_types()
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        store = self.types.typestore
        self.conns = {
            k: self.writer.add_connection(t, m, typestore=store) for k, (t, m) in TOPICS.items()
        }

    def write(self, key, stamp, msg):
        raw = self.types.typestore.serialize_cdr(msg, TOPICS[key][1])
        self.writer.write(self.conns[key], stamp, raw)

    def close(self):
        self.writer.close()


class Ros1Out:
    """ROS 1 bag: the same messages, fields renamed where ROS 1's differ (CameraInfo K, D, ...)."""

    def __init__(self, path):
        from rosbags.rosbag1 import Writer
        from rosbags.typesys import get_typestore, Stores

        from msg_adapters.types import RosbagsTypes

        self.types = rosbags_types()
        self.store = get_typestore(Stores.ROS1_NOETIC)
        self.ros1 = RosbagsTypes(self.store)
        self.writer = Writer(path)
        self.writer.open()
        self.conns = {
            k: self.writer.add_connection(t, m, typestore=self.store)
            for k, (t, m) in TOPICS.items()
        }

    def _convert(self, msg, msgtype):
        values = {}
        for name, (kind, rest) in self.store.fielddefs[msgtype][1]:
            value = next((getattr(msg, a) for a in (name, name.lower()) if hasattr(msg, a)), 0)
            values[name] = self._convert(value, rest) if int(kind) == 2 else value
        return self.store.types[msgtype](**values)

    def write(self, key, stamp, msg):
        msgtype = TOPICS[key][1]
        raw = self.store.serialize_ros1(self._convert(msg, msgtype), msgtype)
        self.writer.write(self.conns[key], stamp, raw)

    def close(self):
        self.writer.close()


def median_ms(fn, items, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        for item in items:
            t0 = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--frames', type=int, default=300, help='frames of the recording (30 Hz)')
    parser.add_argument('--views', type=int, default=30, help='distinct rendered views, looped')
    parser.add_argument('--format', choices=('mcap', 'ros1'), default='mcap')
    parser.add_argument('--png-level', type=int, default=3, help='compressedDepth PNG level')
    parser.add_argument('--repeats', type=int, default=3, help='decode passes over the frames')
    parser.add_argument('--keep', metavar='DIR', help='write the recording here and keep it')
    args = parser.parse_args()

    import cv2
    import torch

    torch.set_num_threads(1)
    print(
        f'load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs, OpenCV '
        f'{cv2.__version__} ({cv2.getNumThreads()} threads)',
        flush=True,
    )
    t0 = time.perf_counter()
    views = render_views(args.views, WIDTH, HEIGHT)
    print(f'rendered {len(views)} views in {time.perf_counter() - t0:.1f} s', flush=True)

    folder = args.keep or tempfile.mkdtemp(prefix='revealnet_decode_')
    bag = os.path.join(folder, 'compressed.bag' if args.format == 'ros1' else 'compressed')
    out = Ros1Out(bag) if args.format == 'ros1' else Rosbag2Out(bag)
    sample = []  # messages decoded in part 1
    t0 = time.perf_counter()
    for i, depth, colour, K, T in noisy_frames(views, args.frames):
        stamp, messages = frame_messages(out.types, i, depth, colour, K, T, args.png_level)
        for key in ('info', 'pose', 'color', 'depth'):
            out.write(key, stamp, messages[key])
        if i < 30:
            sample.append(messages)
    out.close()
    size_mb = (
        sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(folder) for f in fs)
        / 2**20
    )
    print(
        f'wrote {args.frames} frames ({args.frames / RATE_HZ:.0f} s at 30 Hz, {args.format}) in '
        f'{time.perf_counter() - t0:.1f} s: {size_mb:.1f} MB, '
        f'JPEG {np.mean([len(m["color"].data) for m in sample]) / 1024:.0f} KB, '
        f'compressedDepth {np.mean([len(m["depth"].data) for m in sample]) / 1024:.0f} KB '
        'per frame',
        flush=True,
    )

    colours = [m['color'] for m in sample]
    depths = [m['depth'] for m in sample]
    inverse = [
        compressed_depth_from_depth_m(
            depth_m_from_compressed(d), '32FC1', png_level=args.png_level
        )
        for d in depths[:10]
    ]
    jpeg_ms = median_ms(rgb_from_compressed, colours, args.repeats)
    jpeg_cv_ms = median_ms(
        lambda m: cv2.imdecode(np.asarray(m.data), cv2.IMREAD_COLOR), colours, args.repeats
    )
    depth_ms = median_ms(depth_m_from_compressed, depths, args.repeats)
    depth_cv_ms = median_ms(
        lambda m: cv2.imdecode(np.asarray(m.data[12:]), cv2.IMREAD_UNCHANGED), depths, args.repeats
    )
    inverse_ms = median_ms(depth_m_from_compressed, inverse, args.repeats)
    print(f'decode JPEG colour 640x480: {jpeg_ms:.2f} ms (cv2.imdecode alone {jpeg_cv_ms:.2f} ms)')
    print(
        f'decode compressedDepth PNG 16UC1 640x480: {depth_ms:.2f} ms (cv2.imdecode alone '
        f'{depth_cv_ms:.2f} ms); 32FC1 inverse depth: {inverse_ms:.2f} ms',
        flush=True,
    )

    from revealnet_core.inference import untrained_predictor
    from revealnet_ros.replay import ReplayConfig, run_replay

    predictor = untrained_predictor(max_objects=4)
    predictor.config = dataclasses.replace(predictor.config, augmentations=1)
    result_dir = os.path.join(folder, 'result')
    t0 = time.perf_counter()
    result = run_replay(bag, result_dir, predictor, ReplayConfig(progress=False))
    total_s = time.perf_counter() - t0
    run = result.summary['run']
    fused = result.counts['frames fused']
    fps = fused / run['stream_seconds']
    drops = {k: v for k, v in result.counts.items() if k.startswith('dropped')}
    print(
        f'replay ({run["reader"]}): {fused} of {args.frames} frames fused '
        f'({result.counts["frames fused without color"]} without colour, drops {drops or "none"}) '
        f'in {run["stream_seconds"]:.2f} s = {fps:.1f} frames/s = {fps / RATE_HZ:.2f}x real '
        f'time; the whole run with completion and files {total_s:.1f} s'
    )
    if not args.keep:
        shutil.rmtree(folder, ignore_errors=True)
    print(f'replay_compressed_fps: {fps:.1f}')


if __name__ == '__main__':
    main()
