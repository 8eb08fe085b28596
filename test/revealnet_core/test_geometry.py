"""Geometry helpers against naive loops on small hand-computed cases."""

import math

import numpy as np
import pytest
import torch

from revealnet_core.geometry import (
    box_iou,
    box_volume,
    check_intrinsics,
    check_rigid,
    Grid,
    invert_rigid,
    matrix_from_quaternion,
    nms_3d,
    pose_matrix,
    project,
    transform_points,
    unproject_depth,
    voxel_centers,
    voxel_to_world,
    world_to_voxel,
)

K = torch.tensor([[100.0, 0.0, 32.0], [0.0, 110.0, 24.0], [0.0, 0.0, 1.0]])


def test_project_hand_computed():
    points = torch.tensor([[0.0, 0.0, 2.0], [1.0, -0.5, 2.0], [0.2, 0.1, -1.0]])
    uv, z = project(points, K)
    assert torch.allclose(uv[0], torch.tensor([32.0, 24.0]))
    assert torch.allclose(uv[1], torch.tensor([32.0 + 50.0, 24.0 - 27.5]))
    assert torch.isnan(uv[2]).all()
    assert torch.allclose(z, torch.tensor([2.0, 2.0, -1.0]))


def test_unproject_matches_loop_and_inverts_project():
    depth = torch.rand(4, 5) + 0.5
    points = unproject_depth(depth, K)
    for v in range(4):
        for u in range(5):
            d = float(depth[v, u])
            expected = [(u - 32.0) / 100.0 * d, (v - 24.0) / 110.0 * d, d]
            assert torch.allclose(points[v, u], torch.tensor(expected), atol=1e-6)
    uv, _ = project(points.reshape(-1, 3), K)
    grid_v, grid_u = torch.meshgrid(torch.arange(4.0), torch.arange(5.0), indexing='ij')
    assert torch.allclose(uv, torch.stack([grid_u, grid_v], -1).reshape(-1, 2), atol=1e-4)


def test_batched_projection_broadcasts_intrinsics():
    Ks = torch.stack([K, K * torch.tensor([[2.0, 1, 1], [1, 2.0, 1], [1, 1, 1]])])
    points = torch.tensor([[[1.0, 1.0, 1.0]], [[1.0, 1.0, 1.0]]])
    uv, _ = project(points, Ks)
    assert torch.allclose(uv[0, 0], torch.tensor([132.0, 134.0]))
    assert torch.allclose(uv[1, 0], torch.tensor([232.0, 244.0]))


@pytest.mark.parametrize(
    'bad, match',
    [
        (torch.eye(4), 'shape'),
        (torch.tensor([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), 'positive focal'),
        (torch.tensor([[float('nan'), 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), 'NaN'),
    ],
)
def test_check_intrinsics_errors(bad, match):
    with pytest.raises(ValueError, match=match):
        check_intrinsics(bad)


def test_rigid_transforms():
    half = math.pi / 4
    R = matrix_from_quaternion(torch.tensor([0.0, 0.0, math.sin(half), math.cos(half)]))
    assert torch.allclose(
        R, torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=R.dtype), atol=1e-9
    )
    T = pose_matrix(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.0, 0.0, 0.7071068, 0.7071068]))
    check_rigid(T)
    p = transform_points(T, torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64))
    assert torch.allclose(p, torch.tensor([[1.0, 3.0, 3.0]], dtype=torch.float64), atol=1e-6)
    assert torch.allclose(invert_rigid(T) @ T, torch.eye(4, dtype=T.dtype), atol=1e-9)


@pytest.mark.parametrize(
    'T, match',
    [
        (torch.eye(3), 'shape'),
        (torch.diag(torch.tensor([2.0, 1.0, 1.0, 1.0])), 'orthonormal'),
        (torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0])), 'determinant'),
        (torch.tensor([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), 'last row'),
    ],
)
def test_check_rigid_errors(T, match):
    with pytest.raises(ValueError, match=match):
        check_rigid(T)


def test_quaternion_errors():
    with pytest.raises(ValueError, match='non-zero'):
        matrix_from_quaternion(torch.zeros(4))
    with pytest.raises(ValueError, match='finite'):
        matrix_from_quaternion(torch.tensor([float('nan'), 0.0, 0.0, 1.0]))


def test_grid_world_voxel_round_trip():
    grid = Grid(origin_m=(0.5, -1.0, 0.0), voxel_size_m=0.25, dims=(2, 3, 1))
    centers = grid.centers()
    assert centers.shape == (2, 3, 1, 3)
    for i in range(2):
        for j in range(3):
            expected = [0.5 + (i + 0.5) * 0.25, -1.0 + (j + 0.5) * 0.25, 0.125]
            assert torch.allclose(centers[i, j, 0], torch.tensor(expected))
    idx = world_to_voxel(centers.reshape(-1, 3), grid.origin_m, grid.voxel_size_m)
    assert torch.allclose(idx.floor() + 0.5, idx, atol=1e-5)
    assert torch.allclose(voxel_to_world(idx.floor(), grid.origin_m, 0.25), centers.reshape(-1, 3))
    assert np.allclose(grid.max_m, [1.0, -0.25, 0.25])
    assert voxel_centers((1, 1, 1), (0, 0, 0), 1.0).flatten().tolist() == [0.5, 0.5, 0.5]
    with pytest.raises(ValueError, match='voxel_size_m'):
        Grid(origin_m=(0, 0, 0), voxel_size_m=0.0, dims=(1, 1, 1))


def naive_iou(a, b):
    inter = 1.0
    for d in range(3):
        inter *= max(0.0, min(a[d + 3], b[d + 3]) - max(a[d], b[d]))
    vol = [float(np.prod([x[d + 3] - x[d] for d in range(3)])) for x in (a, b)]
    union = vol[0] + vol[1] - inter
    return inter / union if union > 0 else 0.0


def test_box_iou_against_loop():
    a = torch.tensor([[0.0, 0, 0, 2, 2, 2], [1, 1, 1, 3, 3, 3], [5, 5, 5, 6, 6, 6]])
    b = torch.tensor([[0.0, 0, 0, 2, 2, 2], [1, 0, 0, 2, 2, 2], [0, 0, 0, 0, 0, 0]])
    iou = box_iou(a, b)
    for i in range(3):
        for j in range(3):
            assert iou[i, j].item() == pytest.approx(naive_iou(a[i].tolist(), b[j].tolist()))
    assert iou[0, 0] == 1.0 and iou[1, 0].item() == pytest.approx(1 / 15)
    assert box_volume(torch.tensor([[0.0, 0, 0, 1, 2, 3], [1, 1, 1, 0, 0, 0]])).tolist() == [6, 0]


def test_nms_keeps_best_and_suppresses_overlaps():
    boxes = torch.tensor(
        [[0.0, 0, 0, 2, 2, 2], [0.1, 0, 0, 2.1, 2, 2], [3, 3, 3, 4, 4, 4], [0, 0, 0, 1, 2, 2]]
    )
    scores = torch.tensor([0.8, 0.9, 0.5, 0.7])
    keep = nms_3d(boxes, scores, iou_threshold=0.6)
    assert keep.tolist() == [1, 3, 2]
    assert nms_3d(boxes, scores, iou_threshold=0.6, max_keep=1).tolist() == [1]
    assert nms_3d(boxes[:0], scores[:0], 0.5).numel() == 0
