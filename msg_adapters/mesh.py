"""
Fused surface (a ``trimesh.Trimesh`` in the world frame) -> one TRIANGLE_LIST Marker.

A TRIANGLE_LIST lists three points per triangle (vertices are not shared), with per-point colours
taken from the mesh's vertex colours when it has them. Each point costs about 2.5 us to build and
serialise with rclpy, so meshes above ``max_triangles`` are thinned by an even stride over faces
(the marker is a preview; the full mesh goes to files).
"""

import numpy as np

from msg_adapters.objects import _base_marker, _stride_pick, TRIANGLE_LIST
from msg_adapters.types import make_header, rclpy_types


def mesh_marker_from_trimesh(
    mesh,
    frame_id: str,
    stamp_ns: int,
    color_rgba=(0.75, 0.75, 0.75, 1.0),
    use_vertex_colors: bool = True,
    max_triangles: int = 50000,
    ns: str = 'revealnet/scene',
    marker_id: int = 0,
    types=None,
):
    """
    A TRIANGLE_LIST marker of ``mesh`` (vertices in ``frame_id``, metres).

    ``color_rgba`` is the marker colour; with ``use_vertex_colors`` and a mesh that has vertex
    colours, every point also gets its vertex's colour. An empty mesh gives a marker without
    points.
    """
    if max_triangles < 0:
        raise ValueError(f'max_triangles must be >= 0, got {max_triangles}')
    types = rclpy_types() if types is None else types
    vertices = np.asarray(mesh.vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    faces = faces[_stride_pick(len(faces), max_triangles)]
    header = make_header(types, frame_id, stamp_ns)
    fields = _base_marker(types, header, ns, marker_id, TRIANGLE_LIST, color_rgba, (1.0, 1.0, 1.0))
    fields['points'] = types.points(vertices[faces.reshape(-1)])
    visual = getattr(mesh, 'visual', None)
    if use_vertex_colors and getattr(visual, 'kind', None) == 'vertex' and len(faces):
        rgba = np.asarray(visual.vertex_colors, np.float32)[faces.reshape(-1)] / 255.0
        fields['colors'] = types.colors(rgba)
    return types.new('visualization_msgs/msg/Marker', **fields)
