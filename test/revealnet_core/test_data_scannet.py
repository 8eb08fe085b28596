"""ScanNet .sens and Scan2CAD readers on tiny files written in their layouts."""

import json
import os
import struct
import zlib

import numpy as np
import pytest
import trimesh

from revealnet_core.data.scannet import (
    cad_mesh_path,
    iter_sens_frames,
    load_cad_mesh,
    matrix_from_trs,
    parse_scan2cad_entry,
    read_scan2cad_annotations,
    read_sens_header,
    ScanNetConfig,
    scene_from_scannet,
    write_sens,
)
from revealnet_core.data.synthetic.sensor import FrameRenderer
from revealnet_core.data.synthetic.trajectory import look_at

EXAMPLE = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), '..', 'data', 'scan2cad_example_annotation.json'
)
K = np.array([[50.0, 0, 15.5], [0, 50.0, 11.5], [0, 0, 1]])


def _frames(n=3):
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        color = np.zeros((24, 32, 3), np.uint8)
        color[:, :16] = (200, 30, 40)
        color[:, 16:] = (20, 180, 90 + 10 * i)
        depth = np.round(rng.uniform(0.5, 3.0, (24, 32)), 3).astype(np.float32)
        depth[0, 0] = 0.0
        T = look_at(np.array([0.1 * i, 0.0, 1.2]), np.array([2.0, 0.5, 0.5]))
        if i == 1:
            T = np.full((4, 4), -np.inf)
        frames.append((color, depth, T))
    return frames


def test_sens_round_trip(tmp_path):
    path = tmp_path / 'scene.sens'
    frames = _frames()
    write_sens(path, frames, K, depth_shift=1000.0)
    h = read_sens_header(path)
    assert (h.version, h.num_frames, h.depth_shift) == (4, 3, 1000.0)
    assert (h.color_compression, h.depth_compression) == ('jpeg', 'zlib_ushort')
    assert (h.depth_width, h.depth_height, h.color_width, h.color_height) == (32, 24, 32, 24)
    np.testing.assert_allclose(h.K_depth, K, atol=1e-6)
    got = list(iter_sens_frames(path))
    assert [f.index for _, f in got] == [0, 1, 2]
    for (_, f), (color, depth, T) in zip(got, frames):
        if f.index == 1:
            assert f.T_world_cam is None
            continue
        np.testing.assert_allclose(f.T_world_cam, T.astype(np.float32), atol=0)
        np.testing.assert_allclose(f.depth_m(h), depth, atol=5e-4)
        assert f.depth_m(h)[0, 0] == 0
        rgb = f.color_rgb(h).astype(int)  # jpeg: compare away from the colour edge
        assert np.abs(rgb[:, :12] - color[:, :12]).max() <= 8
        assert np.abs(rgb[:, 20:] - color[:, 20:]).max() <= 8
    strided = [f.index for _, f in iter_sens_frames(path, stride=2)]
    assert strided == [0, 2]
    assert [f.index for _, f in iter_sens_frames(path, max_frames=1)] == [0]


def test_sens_corrupt_files_name_the_field(tmp_path):
    path = tmp_path / 'scene.sens'
    write_sens(path, _frames(), K)
    data = path.read_bytes()
    bad = tmp_path / 'bad.sens'
    bad.write_bytes(data[:40])  # version, name length, 9-byte name, part of a matrix
    with pytest.raises(ValueError, match=r'bad.sens.*intrinsic_color'):
        read_sens_header(bad)
    bad.write_bytes(data[: len(data) - 10])
    with pytest.raises(ValueError, match=r'bad.sens.*frame 2 depth_data'):
        list(iter_sens_frames(bad))
    bad.write_bytes(struct.pack('<I', 3) + data[4:])
    with pytest.raises(ValueError, match='version is 3'):
        read_sens_header(bad)
    # Damaged zlib payload of frame 0.
    header = read_sens_header(path)
    _, f0 = next(iter_sens_frames(path))
    i = data.index(f0.depth_data)
    bad.write_bytes(data[:i] + b'\x00' * 8 + data[i + 8 :])
    _, g0 = next(iter_sens_frames(bad))
    with pytest.raises(ValueError, match='frame 0 depth_data'):
        g0.depth_m(header)
    wrong = zlib.compress(b'\x00' * 10)
    f0.depth_data = wrong
    with pytest.raises(ValueError, match='depth_data holds 10 bytes'):
        f0.depth_m(header)


def test_scan2cad_example_annotation():
    scans = read_scan2cad_annotations(EXAMPLE)
    scan = scans['scene0470_00']
    classes = [m.class_id for m in scan.models]
    assert classes == [3, 5, 5, 5, 5, 1, 5]
    # Scan trs: quaternion [qw, qx, qy, qz] = [-0.707, 0.707, 0, 0]: -90 degrees about x.
    np.testing.assert_allclose(scan.M_scan[:3, :3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-9)
    np.testing.assert_allclose(
        scan.M_scan[:3, 3], [-1.743154195486568, -0.6799398784060032, 1.425440548118786]
    )
    m = scan.models[0]
    raw = json.load(open(EXAMPLE))[0]['aligned_models'][0]
    t, q, s = (np.asarray(raw['trs'][k]) for k in ('translation', 'rotation', 'scale'))
    R = trimesh.transformations.quaternion_matrix(q)[:3, :3]  # also [w, x, y, z]
    np.testing.assert_allclose(m.M_cad[:3, :3], R * s, atol=1e-9)  # M = T R S
    np.testing.assert_allclose(
        m.M_cad @ [1, 2, 3, 1], np.r_[t + R @ (s * [1, 2, 3]), 1], atol=1e-9
    )
    np.testing.assert_allclose(m.bbox, raw['bbox'])
    assert m.sym == '__SYM_ROTATE_UP_2' and m.catid_cad == '02747177'
    world = scan.T_world_cad(m)
    np.testing.assert_allclose(world, np.linalg.inv(scan.M_scan) @ m.M_cad)


def test_scan2cad_errors_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="misses 'trs'"):
        parse_scan2cad_entry({'id_scan': 'x', 'aligned_models': []})
    entry = {
        'id_scan': 'x',
        'trs': {'translation': [0, 0, 0], 'rotation': [1, 0, 0, 0], 'scale': [1, 1, 1]},
        'aligned_models': [
            {
                'catid_cad': '03001627',
                'id_cad': 'a',
                'trs': {'translation': [0, 0], 'rotation': [1, 0, 0, 0], 'scale': [1, 1, 1]},
            }
        ],
    }
    with pytest.raises(ValueError, match=r'aligned_models\[0\]\.trs'):
        parse_scan2cad_entry(entry)
    bad = tmp_path / 'a.json'
    bad.write_text('{"truncated": ')
    with pytest.raises(ValueError, match='a.json'):
        read_scan2cad_annotations(bad)
    with pytest.raises(ValueError, match='zero'):
        matrix_from_trs({'translation': [0, 0, 0], 'rotation': [0, 0, 0, 0], 'scale': [1, 1, 1]})


def _write_cube_obj(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    v = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    quads = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    lines = ['# cube'] + [f'v {a} {b} {c}' for a, b, c in v]
    lines += ['vt 0 0'] + ['f ' + ' '.join(f'{i}/1' for i in q) for q in quads]
    path.write_text('\n'.join(lines) + '\n')


def test_obj_loader(tmp_path):
    p = tmp_path / 'cube.obj'
    _write_cube_obj(p)
    v, f = load_cad_mesh(p)
    assert v.shape == (8, 3) and f.shape == (12, 3)
    np.testing.assert_allclose(trimesh.Trimesh(v, f).area, 6.0)
    (tmp_path / 'bad.obj').write_text('v 0 0 0\nf 1 2 x\n')
    with pytest.raises(ValueError, match='bad.obj: line 2'):
        load_cad_mesh(tmp_path / 'bad.obj')


def test_scene_from_scannet_fuses_and_voxelises(tmp_path):
    shapenet = tmp_path / 'shapenet'
    _write_cube_obj(tmp_path / cad_mesh_path(shapenet, '03001627', 'chair0'))
    _write_cube_obj(tmp_path / cad_mesh_path(shapenet, '03636649', 'lamp0'))  # not a class
    yaw = np.radians(30)
    trs_cad = {
        'translation': [1.5, 0.5, 0.4],
        'scale': [0.6, 0.5, 0.8],
        'rotation': [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
    }
    entry = {
        'id_scan': 'scene9999_00',
        'trs': {'translation': [0, 0, 0], 'rotation': [1, 0, 0, 0], 'scale': [1, 1, 1]},
        'aligned_models': [
            {
                'catid_cad': '03001627',
                'id_cad': 'chair0',
                'trs': trs_cad,
                'bbox': [0.5, 0.5, 0.5],
                'center': [0, 0, 0],
                'sym': '__SYM_NONE',
            },
            {'catid_cad': '03636649', 'id_cad': 'lamp0', 'trs': trs_cad},
        ],
    }
    scan = parse_scan2cad_entry(entry)
    M = matrix_from_trs(trs_cad)
    corners = np.array([(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    world_corners = corners @ M[:3, :3].T + M[:3, 3]
    cube = trimesh.Trimesh(*load_cad_mesh(cad_mesh_path(shapenet, '03001627', 'chair0')))
    cube.apply_transform(M)
    floor = trimesh.creation.box(bounds=[[-1, -1, -0.05], [3, 2, 0.0]])
    world = trimesh.util.concatenate([cube, floor])
    renderer = FrameRenderer(world, K, 24, 32)
    frames = []
    for i, x in enumerate((-0.6, -0.4, -0.2, 0.0)):
        T = look_at(np.array([x, -0.3 + 0.3 * i, 1.3]), np.array([1.5, 0.5, 0.4]))
        depth, _, _ = renderer.render(T)
        frames.append((np.full((24, 32, 3), 120, np.uint8), depth, T))
    sens = tmp_path / 'scene9999_00.sens'
    write_sens(sens, frames, K)
    sample = scene_from_scannet(sens, scan, shapenet, ScanNetConfig(frame_stride=1))
    assert sample.name == 'scene9999_00' and len(sample.objects) == 1
    obj = sample.objects[0]
    assert obj.class_id == 5
    np.testing.assert_allclose(
        obj.box_m, np.r_[world_corners.min(0), world_corners.max(0)], atol=1e-9
    )
    v = sample.grid.voxel_size_m
    idx = np.argwhere(obj.complete) + obj.offset_vox
    lo = np.asarray(sample.grid.origin_m) + idx.min(0) * v
    hi = np.asarray(sample.grid.origin_m) + (idx.max(0) + 1) * v
    clipped_hi = np.minimum(world_corners.max(0), sample.grid.max_m)
    np.testing.assert_array_less(
        lo - 1e-9, np.maximum(world_corners.min(0), sample.grid.origin_m) + 1e-9
    )
    assert np.all(hi >= clipped_hi - 1e-9) and np.all(hi - v <= clipped_hi + 1e-9)
    assert obj.observed.any() and not (obj.observed & ~obj.complete).any()
    assert 0 < obj.observed_fraction < 1  # the back of the box was never seen
    assert 1 <= len(sample.keyframes) <= 4
    assert sample.known.any()
