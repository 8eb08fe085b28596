"""Export of completion results: objects.json, per-object PLY + NPZ, scene mesh, preview."""

import json
import os

import numpy as np
import pytest
import trimesh

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion import KeyframeStore, TSDFConfig, TSDFVolume
from revealnet_core.io.results import (
    ExportConfig,
    load_object_grid,
    occupancy_mesh,
    write_results,
)
from revealnet_core.objects import CompletedObject


def _volume():
    from revealnet_core.data.synthetic.render import render_depth

    scene = trimesh.util.concatenate(
        [
            trimesh.creation.box(
                extents=(0.6, 0.6, 0.6),
                transform=trimesh.transformations.translation_matrix([0, 0, 0.3]),
            ),
            trimesh.creation.box(extents=(3.0, 3.0, 0.02)),
        ]
    )
    K = np.array([[40.0, 0, 31.5], [0, 40.0, 23.5], [0, 0, 1]])
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.05, max_depth_m=4.0))
    for angle in (-0.4, 0.0, 0.4):
        position = np.array([2.0 * np.cos(angle), 2.0 * np.sin(angle), 1.2])
        T = look_at(position, [0, 0, 0.3])
        depth, _ = render_depth(scene, K, T, 48, 64)
        volume.integrate(depth, K, T, color=np.full((48, 64, 3), 120, np.uint8))
    return volume


def _object(obj_id=2, class_id=5):
    occupancy = np.zeros((3, 4, 2), bool)
    occupancy[1:3, 1:4, :] = True
    observed = occupancy.copy()
    observed[2] = False
    return CompletedObject(
        id=obj_id,
        class_id=class_id,
        score=0.75,
        box_min_m=np.array([0.05, 0.05, 0.0]),
        box_max_m=np.array([0.15, 0.2, 0.1]),
        origin_m=np.array([0.0, 0.0, 0.0]),
        voxel_size_m=0.05,
        occupancy=occupancy,
        observed=observed,
    )


@pytest.mark.parametrize('style', ['marching_cubes', 'cubes'])
def test_occupancy_mesh_covers_the_voxels(style):
    obj = _object()
    mesh = occupancy_mesh(obj, style)
    lo, hi = mesh.bounds
    # occupied voxels x 1..2, y 1..3, z 0..1 of 0.05 m: box [0.05, 0.15] x [0.05, 0.2] x [0, 0.1]
    # (marching cubes' 0.5 level lies half way between a voxel centre and its empty neighbour)
    np.testing.assert_allclose(lo, [0.05, 0.05, 0.0], atol=1e-6)
    np.testing.assert_allclose(hi, [0.15, 0.2, 0.1], atol=1e-6)
    if style == 'cubes':
        assert len(mesh.faces) == 12 * obj.num_voxels
    else:
        assert mesh.is_watertight
    assert (mesh.visual.vertex_colors[:, :3] == [255, 224, 25]).all()  # chair colour


def test_write_results(tmp_path):
    volume = _volume()
    objects = [_object(0, 5), _object(1, 1)]
    os.makedirs(tmp_path / 'objects')
    (tmp_path / 'objects' / '9_sofa.ply').write_bytes(b'stale')
    (tmp_path / 'objects' / 'notes.txt').write_text('kept')
    summary = write_results(
        str(tmp_path),
        objects,
        volume,
        KeyframeStore().keyframes(),
        frame_counts={'fused': 3},
        extra={'bag': 'x'},
    )
    assert sorted(os.listdir(tmp_path)) == [
        'objects',
        'objects.json',
        'preview.png',
        'scene_mesh.ply',
    ]
    assert sorted(os.listdir(tmp_path / 'objects')) == [
        '0_chair.npz',
        '0_chair.ply',
        '1_table.npz',
        '1_table.ply',
        'notes.txt',
    ]
    with open(tmp_path / 'objects.json') as f:
        on_disk = json.load(f)
    assert on_disk == json.loads(json.dumps(summary))
    first = on_disk['objects'][0]
    for key, value in objects[0].summary().items():
        assert first[key] == value
    assert first['voxels'] == 12 and first['observed_fraction'] == 0.5
    assert first['mesh'] == 'objects/0_chair.ply' and first['dims'] == [3, 4, 2]
    assert on_disk['frames'] == {'fused': 3} and on_disk['run'] == {'bag': 'x'}
    assert on_disk['volume']['frames_integrated'] == 3 and on_disk['volume']['keyframes'] == 0

    grid = load_object_grid(str(tmp_path / 'objects' / '0_chair.npz'))
    np.testing.assert_array_equal(grid['occupancy'], objects[0].occupancy)
    np.testing.assert_array_equal(grid['observed'], objects[0].observed)
    assert float(grid['voxel_size_m']) == 0.05 and int(grid['class_id']) == 5
    with np.load(tmp_path / 'objects' / '1_table.npz', allow_pickle=False) as data:
        assert data['occupancy'].dtype == bool

    scene = trimesh.load(str(tmp_path / 'scene_mesh.ply'), process=False)
    assert len(scene.faces) > 100 and len(scene.faces) == on_disk['volume']['scene_mesh_faces']
    assert scene.bounds[1][2] == pytest.approx(0.6, abs=0.08)  # the top of the box
    obj_mesh = trimesh.load(str(tmp_path / 'objects' / '1_table.ply'), process=False)
    assert len(obj_mesh.faces) > 0

    import matplotlib.image

    image = matplotlib.image.imread(str(tmp_path / 'preview.png'))
    assert image.shape[0] > 300 and image.shape[1] > 600
    assert image[..., :3].std() > 0.05  # not blank


def test_empty_results(tmp_path):
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.05))
    summary = write_results(str(tmp_path), [], volume, config=ExportConfig(preview=True))
    assert summary['num_objects'] == 0 and summary['volume']['observed_dims'] is None
    assert os.path.getsize(tmp_path / 'scene_mesh.ply') > 0
    assert os.path.exists(tmp_path / 'preview.png')


def test_load_object_grid_errors(tmp_path):
    bad = tmp_path / 'bad.npz'
    bad.write_bytes(b'not a zip')
    with pytest.raises(ValueError, match='bad.npz'):
        load_object_grid(str(bad))
    other = tmp_path / 'other.npz'
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ValueError, match=r'other.npz: not a RevealNet object grid'):
        load_object_grid(str(other))
    with pytest.raises(ValueError, match='object_mesh'):
        ExportConfig(object_mesh='points')
    assert CLASS_NAMES[5] == 'chair'
