"""
The main job end to end, without a ROS install.

1. Generate a synthetic room deterministically and scan it from one side (backs hidden).
2. Record the scan as an MCAP rosbag with standard topics: rgb8 colour, 16UC1 depth in
   millimetres, CameraInfo and PoseStamped in ``map``.
3. Replay the bag through fusion and RevealNet (``revealnet_ros.replay.run_replay``).
4. Compare every detection with the scene's ground truth (class, box IoU, completion IoU,
   observed fraction) and write ``report.md`` / ``report.json`` beside the replay's outputs.
"""

from dataclasses import dataclass, field, replace
import json
import os

import numpy as np

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.sample import SceneSample
from revealnet_core.data.synthetic.rooms import RoomConfig
from revealnet_core.data.synthetic.scene import scene_room, SceneConfig
from revealnet_core.data.synthetic.trajectory import free_mask, look_at
from revealnet_core.io.atomic import atomic_write

DEMO_TOPICS = {
    'color': ('/camera/color/image_raw', 'sensor_msgs/msg/Image'),
    'depth': ('/camera/aligned_depth_to_color/image_raw', 'sensor_msgs/msg/Image'),
    'info': ('/camera/color/camera_info', 'sensor_msgs/msg/CameraInfo'),
    'pose': ('/camera/pose', 'geometry_msgs/msg/PoseStamped'),
}


@dataclass(frozen=True)
class DemoConfig:
    """The demo scene and its one-sided scan."""

    seed: int = 2_000_017  # a test-split seed: never seen in training
    min_classes: int = 4  # the first seed from `seed` on with this many classes
    scene: SceneConfig = field(
        default_factory=lambda: SceneConfig(
            render_width=640,
            render_height=480,
            num_frames=60,
            room=RoomConfig(
                min_size_m=4.0, max_size_m=5.5, min_objects=6, max_objects=9, max_clutter=1
            ),
        )
    )
    camera_height_m: float = 1.5
    preview_elev_deg: float = 40.0  # the preview looks from the far (+y) side
    preview_azim_deg: float = 70.0
    frame_rate_hz: float = 15.0
    camera_frame: str = 'camera_color_optical_frame'
    world_frame: str = 'map'


def one_sided_trajectory(
    rng: np.random.Generator, room, num_frames: int, height_m: float = 1.5
) -> np.ndarray:
    """
    Poses ``(num_frames, 4, 4)`` walking along the ``y = 0`` wall, looking into the room.

    The camera stays on one side, so the far sides of the objects are never seen. ``rng`` is
    unused (the path is a function of the room only) but kept for the trajectory interface.
    """
    W, D = room.size_m
    xs = np.linspace(0.2 * W, 0.8 * W, num_frames)
    ys = np.linspace(0.3, 0.45 * D, 12)
    poses = np.zeros((num_frames, 4, 4))
    for i, x in enumerate(xs):
        free = free_mask(room, np.stack([np.full_like(ys, x), ys], axis=1), 0.2)
        y = ys[int(np.argmax(free))] if free.any() else 0.3
        sweep = 0.5 * np.sin(2 * np.pi * i / max(num_frames - 1, 1))  # pan left and right
        target = np.array([x + sweep * W * 0.4, 0.65 * D, 0.45])
        poses[i] = look_at(np.array([x, y, height_m]), target)
    return poses


def pick_demo_seed(config: DemoConfig) -> int:
    """The first seed from ``config.seed`` on whose room has ``min_classes`` classes."""
    from revealnet_core.data.synthetic.furniture import CLUTTER

    for seed in range(config.seed, config.seed + 1000):
        room = scene_room(seed, config.scene)
        classes = {o.model.class_id for o in room.objects} - {CLUTTER}
        if len(classes) >= config.min_classes:
            return seed
    raise ValueError(f'no room with {config.min_classes} classes in seeds {config.seed}+1000')


def record_demo_bag(bag_path: str, config: DemoConfig = DemoConfig(), device='cpu') -> SceneSample:
    """
    Generate the demo scene, write its scan to ``bag_path`` (MCAP) and return the ground truth.

    Raises ValueError if ``bag_path`` exists (rosbags never overwrites a bag).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from msg_adapters.camera_info import camera_info_from_intrinsics
    from msg_adapters.image import image_from_array, image_from_depth_m
    from msg_adapters.pose import pose_stamped_from_matrix
    from msg_adapters.types import rosbags_types
    from revealnet_core.data.synthetic.scene import generate_scene

    if os.path.exists(bag_path):
        raise ValueError(f'{bag_path} exists; remove it or choose another path')
    types = rosbags_types()
    writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns = {
        k: writer.add_connection(t, m, typestore=types.typestore)
        for k, (t, m) in DEMO_TOPICS.items()
    }
    period_ns = int(1e9 / config.frame_rate_hz)
    frame_index = [0]
    cam, world = config.camera_frame, config.world_frame

    def write_frame(color_rgb, depth_m, K, T_world_cam):
        stamp = 1_700_000_000_000_000_000 + frame_index[0] * period_ns
        frame_index[0] += 1
        H, W = depth_m.shape
        messages = {
            'info': camera_info_from_intrinsics(
                K, W, H, frame_id=cam, stamp_ns=stamp, types=types
            ),
            'pose': pose_stamped_from_matrix(T_world_cam, world, stamp, types=types),
            'color': image_from_array(color_rgb, 'rgb8', cam, stamp, types=types),
            'depth': image_from_depth_m(depth_m, '16UC1', cam, stamp, types=types),
        }
        for key, msg in messages.items():
            msgtype = DEMO_TOPICS[key][1]
            writer.write(conns[key], stamp, types.typestore.serialize_cdr(msg, msgtype))

    seed = pick_demo_seed(config)

    def trajectory(rng, room, num_frames):
        return one_sided_trajectory(rng, room, num_frames, config.camera_height_m)

    try:
        sample = generate_scene(
            seed,
            config.scene,
            name=f'demo_{seed}',
            device=device,
            trajectory=trajectory,
            on_frame=write_frame,
        )
    finally:
        writer.close()
    return sample


def compare_with_ground_truth(objects, sample: SceneSample) -> dict:
    """
    Match each detection to the ground-truth object it overlaps most (completion IoU).

    Returns ``{'detections': [...], 'missed': [...]}`` with per detection the matched ground
    truth's class, box IoU, completion IoU and observed fraction.
    """
    from revealnet_core.evaluation.metrics import (
        annotation_masks,
        box_iou_m,
        mask_iou,
        prediction_masks,
    )

    gt = sample.objects
    pred_masks = [prediction_masks(o, sample.grid)[0] for o in objects]
    gt_masks = [annotation_masks(a, sample.grid)[0] for a in gt]
    completion_iou = mask_iou(pred_masks, gt_masks)
    box_iou = box_iou_m(
        np.array([np.concatenate([o.box_min_m, o.box_max_m]) for o in objects]).reshape(-1, 6),
        np.array([a.box_m for a in gt]).reshape(-1, 6),
    )
    detections, matched = [], set()
    for i, obj in enumerate(objects):
        row = {
            'id': obj.id,
            'class': obj.class_name,
            'score': round(float(obj.score), 3),
            'observed_fraction': round(obj.observed_fraction, 3),
            'gt_class': None,
            'box_iou': 0.0,
            'completion_iou': 0.0,
            'gt_observed_fraction': None,
        }
        if len(gt):
            j = int(np.argmax(completion_iou[i] + 1e-6 * box_iou[i]))
            if box_iou[i, j] > 0:
                matched.add(j)
                row.update(
                    gt_class=CLASS_NAMES[gt[j].class_id],
                    box_iou=round(float(box_iou[i, j]), 3),
                    completion_iou=round(float(completion_iou[i, j]), 3),
                    gt_observed_fraction=round(float(gt[j].observed_fraction), 3),
                )
        detections.append(row)
    missed = [
        {
            'class': CLASS_NAMES[a.class_id],
            'box_m': [round(float(v), 3) for v in a.box_m],
            'observed_fraction': round(float(a.observed_fraction), 3),
        }
        for j, a in enumerate(gt)
        if j not in matched
    ]
    return {'detections': detections, 'missed': missed}


def report_table(comparison: dict) -> str:
    """Markdown table of the detections and the missed ground-truth objects."""
    lines = [
        '| id | class | score | gt class | box IoU | completion IoU | observed |',
        '|---:|---|---:|---|---:|---:|---:|',
    ]
    for d in comparison['detections']:
        ok = '' if d['gt_class'] in (None, d['class']) else ' (wrong class)'
        lines.append(
            f'| {d["id"]} | {d["class"]} | {d["score"]:.2f} | {d["gt_class"] or "-"}'
            f'{ok} | {d["box_iou"]:.2f} | {d["completion_iou"]:.2f} | '
            f'{d["observed_fraction"]:.2f} |'
        )
    for m in comparison['missed']:
        lines.append(f'| - | (missed) | - | {m["class"]} | - | - | {m["observed_fraction"]:.2f} |')
    return '\n'.join(lines)


DEMO_ENTRIES = ('demo_scan', 'report.md', 'report.json')  # beside the replay's result files


def run_demo(
    out_dir: str, predictor, config: DemoConfig = DemoConfig(), progress: bool = True
) -> dict:
    """Record, replay and report; returns the comparison and the paths written."""
    from revealnet_ros.replay import ReplayConfig, run_replay

    os.makedirs(out_dir, exist_ok=True)
    bag_path = os.path.join(out_dir, 'demo_scan')
    if os.path.exists(bag_path):
        import shutil

        shutil.rmtree(bag_path)
    print(f'[1/3] generating and scanning the demo room -> {bag_path}', flush=True)
    sample = record_demo_bag(bag_path, config)
    print(f'[2/3] replaying {bag_path} through fusion + RevealNet', flush=True)
    result = run_replay(
        bag_path,
        out_dir,
        predictor,
        replace(
            ReplayConfig(),
            progress=progress,
            world_frame=config.world_frame,
            keep_entries=DEMO_ENTRIES,
        ),
    )
    # Redraw the preview from behind the objects, where the scan never looked.
    import trimesh

    from revealnet_core.io.results import ExportConfig, write_preview

    scene_mesh = trimesh.load(os.path.join(out_dir, 'scene_mesh.ply'), process=False)
    write_preview(
        os.path.join(out_dir, 'preview.png'),
        result.objects,
        scene_mesh,
        ExportConfig(
            preview_elev_deg=config.preview_elev_deg, preview_azim_deg=config.preview_azim_deg
        ),
    )
    print('[3/3] comparing with the ground truth', flush=True)
    comparison = compare_with_ground_truth(result.objects, sample)
    comparison['scene'] = sample.name
    comparison['ground_truth'] = [
        {
            'class': CLASS_NAMES[a.class_id],
            'box_m': [round(float(v), 3) for v in a.box_m],
            'observed_fraction': round(float(a.observed_fraction), 3),
        }
        for a in sample.objects
    ]
    table = report_table(comparison)
    with atomic_write(os.path.join(out_dir, 'report.json'), 'w') as f:
        json.dump(comparison, f, indent=2)
    with atomic_write(os.path.join(out_dir, 'report.md'), 'w') as f:
        f.write(
            f'# RevealNet demo: {sample.name}\n\n{len(sample.objects)} ground-truth objects, '
            f'{len(result.objects)} detections.\n\n{table}\n'
        )
    comparison['table'] = table
    comparison['bag'] = bag_path
    return comparison
