"""The demo's pipeline end to end on a small scene (CI keeps `make demo` working)."""

import json
import os

import numpy as np
import pytest

from revealnet_core.data.synthetic.rooms import RoomConfig
from revealnet_core.data.synthetic.scene import SceneConfig
from revealnet_core.inference import untrained_predictor
from revealnet_ros.bag_io import open_bag
from revealnet_ros.demo import (
    compare_with_ground_truth,
    DemoConfig,
    one_sided_trajectory,
    run_demo,
)

SMALL = DemoConfig(
    scene=SceneConfig(
        render_width=160,
        render_height=120,
        num_frames=10,
        room=RoomConfig(
            min_size_m=3.0, max_size_m=3.5, min_objects=4, max_objects=5, max_clutter=0
        ),
    ),
    min_classes=2,
)


@pytest.mark.slow
def test_demo_pipeline_writes_every_output(tmp_path):
    out = str(tmp_path / 'demo')
    result = run_demo(out, untrained_predictor(), SMALL, progress=False)
    for name in ('objects.json', 'scene_mesh.ply', 'preview.png', 'report.md', 'report.json'):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    summary = json.load(open(os.path.join(out, 'objects.json')))
    assert len(summary['objects']) == len(result['detections'])
    assert len(result['ground_truth']) >= 2
    # The bag holds the standard topics, one message of each per frame.
    source = open_bag(result['bag'])
    try:
        counts = {t.name: (t.msgtype, t.count) for t in source.topics}
    finally:
        source.close()
    assert counts['/camera/color/image_raw'] == ('sensor_msgs/msg/Image', 10)
    assert counts['/camera/aligned_depth_to_color/image_raw'][1] == 10
    assert counts['/camera/pose'] == ('geometry_msgs/msg/PoseStamped', 10)
    assert counts['/camera/color/camera_info'] == ('sensor_msgs/msg/CameraInfo', 10)
    # A second run into the same folder replaces the result and keeps the demo's own files.
    again = run_demo(out, untrained_predictor(), SMALL, progress=False)
    assert sorted(os.listdir(out)) == sorted(
        ['demo_scan', 'objects', 'objects.json', 'preview.png', 'report.json', 'report.md']
        + ['scene_mesh.ply']
    )
    assert open_bag(again['bag']).topics


def test_compare_with_ground_truth_scores_the_truth_as_perfect(tmp_path):
    from revealnet_core.data.synthetic.scene import generate_scene
    from revealnet_core.objects import CompletedObject

    sample = generate_scene(5, SMALL.scene)
    v = sample.grid.voxel_size_m
    truth = [
        CompletedObject(
            id=i,
            class_id=a.class_id,
            score=1.0,
            box_min_m=a.box_m[:3],
            box_max_m=a.box_m[3:],
            origin_m=np.asarray(sample.grid.origin_m) + a.offset_vox * v,
            voxel_size_m=v,
            occupancy=a.complete,
            observed=a.observed,
        )
        for i, a in enumerate(sample.objects)
    ]
    comparison = compare_with_ground_truth(truth, sample)
    assert comparison['missed'] == []
    for row, a in zip(comparison['detections'], sample.objects):
        assert row['box_iou'] == 1.0 and row['completion_iou'] == 1.0
        assert row['gt_class'] == row['class']
        assert row['observed_fraction'] == round(a.observed_fraction, 3)


def test_one_sided_trajectory_stays_on_one_side():
    from revealnet_core.data.synthetic.rooms import make_room

    room = make_room(np.random.default_rng(0), RoomConfig(min_size_m=4, max_size_m=5))
    poses = one_sided_trajectory(None, room, 20)
    W, D = room.size_m
    assert np.all(poses[:, 1, 3] <= 0.45 * D + 1e-9)
    assert np.allclose(poses[:, 2, 3], 1.5)
    assert np.all(poses[:, 1, 2] > 0)  # optical axis points into the room (+y)
