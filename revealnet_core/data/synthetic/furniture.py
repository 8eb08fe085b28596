"""
Procedural furniture for the eight classes (several sub-types each) and non-class clutter.

Every model is built in its own frame: z up, metres, the footprint centred on the origin, the
bottom at ``z = 0`` and the front facing ``-y`` (so its back is at ``+y``; a model placed against
a wall gets the yaw that turns ``+y`` towards the wall). A model is a list of convex parts (boxes,
cylinders, spheres), each a small closed triangle mesh, so occupancy and intersection tests are
exact per part. Dimensions are drawn from real-world ranges; thin parts (legs, poles, frames) are
3-6 cm wide.
"""

from dataclasses import dataclass, field

import numpy as np
import trimesh

CLUTTER = -1  # class id of objects that are not one of the eight classes

# Part roles, used to colour parts (main body, frame/legs, small details).
ROLE_MAIN, ROLE_FRAME, ROLE_DETAIL = 0, 1, 2


@dataclass
class Part:
    """One convex closed mesh: vertices ``(V, 3)`` float64 metres, faces ``(F, 3)`` int64."""

    vertices: np.ndarray
    faces: np.ndarray
    role: int = ROLE_MAIN


@dataclass
class ObjectModel:
    """A piece of furniture (or clutter) in its own frame (see the module docstring)."""

    class_id: int  # 0..7, or CLUTTER
    kind: str  # sub-type, e.g. 'chair_pedestal'
    parts: list[Part] = field(default_factory=list)

    @property
    def bounds_m(self) -> np.ndarray:
        """``(2, 3)`` min and max corner of all parts."""
        v = np.concatenate([p.vertices for p in self.parts])
        return np.stack([v.min(0), v.max(0)])

    @property
    def top_z_m(self) -> float:
        return float(self.bounds_m[1, 2])

    def mesh(self) -> trimesh.Trimesh:
        """All parts as one mesh (parts may overlap; the mesh is not a closed solid)."""
        vertices, faces, _ = merge_parts(self.parts)
        return trimesh.Trimesh(vertices, faces, process=False)

    def transformed(self, T: np.ndarray) -> 'ObjectModel':
        """A copy with every part moved by the 4x4 rigid transform ``T``."""
        T = np.asarray(T, dtype=np.float64)
        parts = [Part(p.vertices @ T[:3, :3].T + T[:3, 3], p.faces, p.role) for p in self.parts]
        return ObjectModel(self.class_id, self.kind, parts)


def merge_parts(parts: list[Part]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate parts: vertices ``(V, 3)``, faces ``(F, 3)``, owning part per face ``(F,)``."""
    vertices, faces, owner = [], [], []
    offset = 0
    for i, p in enumerate(parts):
        vertices.append(p.vertices)
        faces.append(p.faces + offset)
        owner.append(np.full(len(p.faces), i, np.int64))
        offset += len(p.vertices)
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(owner)


# --- primitives ---------------------------------------------------------------------------------


def _from_mesh(mesh: trimesh.Trimesh, role: int) -> Part:
    return Part(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), role)


def box(size, center, role: int = ROLE_MAIN, yaw_rad: float = 0.0) -> Part:
    """Box of extents ``size`` (3,) centred at ``center`` (3,), turned by ``yaw_rad`` about z."""
    T = _yaw_matrix(yaw_rad)
    T[:3, 3] = center
    return _from_mesh(
        trimesh.creation.box(extents=np.asarray(size, np.float64), transform=T), role
    )


def box_from_bounds(lo, hi, role: int = ROLE_MAIN) -> Part:
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return box(hi - lo, (lo + hi) / 2, role)


def cylinder(
    radius: float, z0: float, z1: float, xy=(0.0, 0.0), role: int = ROLE_MAIN, sections: int = 16
) -> Part:
    """Vertical cylinder from height ``z0`` to ``z1`` around ``xy``."""
    T = np.eye(4)
    T[:3, 3] = (xy[0], xy[1], (z0 + z1) / 2)
    return _from_mesh(
        trimesh.creation.cylinder(radius=radius, height=z1 - z0, sections=sections, transform=T),
        role,
    )


def sphere(radius: float, center, role: int = ROLE_MAIN, scale_z: float = 1.0) -> Part:
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    v = np.asarray(mesh.vertices, np.float64) * (1.0, 1.0, scale_z) + np.asarray(center)
    return Part(v, np.asarray(mesh.faces, np.int64), role)


def _yaw_matrix(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _ring(
    radius_x: float,
    radius_y: float,
    z0: float,
    z1: float,
    thickness: float,
    segments: int,
    role: int = ROLE_MAIN,
) -> list[Part]:
    """Thin wall around an ellipse made of ``segments`` boxes (each convex)."""
    parts = []
    for i in range(segments):
        a0, a1 = 2 * np.pi * i / segments, 2 * np.pi * (i + 1) / segments
        p0 = np.array([radius_x * np.cos(a0), radius_y * np.sin(a0)])
        p1 = np.array([radius_x * np.cos(a1), radius_y * np.sin(a1)])
        mid, d = (p0 + p1) / 2, p1 - p0
        length = np.linalg.norm(d) + thickness  # overlap neighbours so the wall is closed
        parts.append(
            box(
                (length, thickness, z1 - z0),
                (mid[0], mid[1], (z0 + z1) / 2),
                role,
                yaw_rad=float(np.arctan2(d[1], d[0])),
            )
        )
    return parts


def _legs(
    half_x: float,
    half_y: float,
    z1: float,
    width: float,
    rng,
    round_legs: bool = False,
    z0: float = 0.0,
) -> list[Part]:
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (half_x - width / 2), sy * (half_y - width / 2)
            if round_legs:
                parts.append(cylinder(width / 2, z0, z1, (x, y), ROLE_FRAME, sections=8))
            else:
                parts.append(box((width, width, z1 - z0), (x, y, (z0 + z1) / 2), ROLE_FRAME))
    return parts


# --- the eight classes ------------------------------------------------------------------------


def make_display(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    """Monitors on a stand or on an arm (for desks) and TVs on a floor stand."""
    kind = kind or str(rng.choice(['display_stand', 'display_arm', 'display_floor']))
    parts = []
    if kind == 'display_floor':
        width = rng.uniform(0.9, 1.4)
    else:
        width = rng.uniform(0.45, 0.8)
    screen_h = width * rng.uniform(0.52, 0.65)
    thick = rng.uniform(0.02, 0.05)
    if kind == 'display_stand':
        base_w, base_d = rng.uniform(0.18, 0.3), rng.uniform(0.14, 0.22)
        parts.append(box((base_w, base_d, 0.015), (0, 0, 0.0075), ROLE_FRAME))
        neck_h = rng.uniform(0.08, 0.2)
        parts.append(
            box((0.05, 0.03, neck_h + 0.1), (0, 0.03, 0.015 + (neck_h + 0.1) / 2), ROLE_FRAME)
        )
        z0 = 0.015 + neck_h
        parts.append(
            box((width, thick, screen_h), (0, 0.03 - 0.015 - thick / 2, z0 + screen_h / 2))
        )
    elif kind == 'display_arm':
        reach = rng.uniform(0.15, 0.3)
        pole_h = max(rng.uniform(0.35, 0.55), screen_h / 2 + 0.12)
        parts.append(box((0.08, 0.08, 0.04), (0, reach / 2, 0.02), ROLE_FRAME))
        parts.append(cylinder(0.018, 0.04, pole_h, (0, reach / 2), ROLE_FRAME, sections=8))
        parts.append(box((0.04, reach, 0.04), (0, 0, pole_h - 0.05), ROLE_FRAME))
        parts.append(box((width, thick, screen_h), (0, -reach / 2 - thick / 2, pole_h - 0.05)))
    else:  # display_floor: a TV on a pedestal stand
        base_r = rng.uniform(0.2, 0.3)
        parts.append(cylinder(base_r, 0.0, 0.02, role=ROLE_FRAME, sections=16))
        z0 = rng.uniform(0.6, 0.9)
        parts.append(
            box(
                (0.06, 0.04, z0 + screen_h * 0.5), (0, 0.05, (z0 + screen_h * 0.5) / 2), ROLE_FRAME
            )
        )
        parts.append(
            box((width, thick, screen_h), (0, 0.05 - 0.02 - thick / 2, z0 + screen_h / 2))
        )
    return _recentre(ObjectModel(0, kind, parts))


def make_table(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(
        rng.choice(
            [
                'table_rect',
                'table_round_pedestal',
                'table_round_legs',
                'table_desk',
                'table_coffee',
            ]
        )
    )
    top_t = rng.uniform(0.02, 0.05)
    leg_w = rng.uniform(0.03, 0.06)
    height = rng.uniform(0.7, 0.78)
    parts = []
    if kind in ('table_rect', 'table_coffee'):
        if kind == 'table_coffee':
            height = rng.uniform(0.38, 0.5)
            w, d = rng.uniform(0.8, 1.3), rng.uniform(0.45, 0.7)
        else:
            w, d = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0)
        parts.append(box((w, d, top_t), (0, 0, height - top_t / 2)))
        inset = rng.uniform(0.0, 0.08)
        parts += _legs(
            w / 2 - inset,
            d / 2 - inset,
            height - top_t,
            leg_w,
            rng,
            round_legs=bool(rng.random() < 0.3),
        )
        if kind == 'table_coffee' and rng.random() < 0.5:
            parts.append(
                box(
                    (w - 2 * inset - 0.02, d - 2 * inset - 0.02, 0.02),
                    (0, 0, rng.uniform(0.08, 0.15)),
                )
            )
        elif rng.random() < 0.5:  # apron under the top
            parts.append(
                box(
                    (w - 2 * inset - leg_w, 0.02, 0.08),
                    (0, d / 2 - inset - leg_w / 2, height - top_t - 0.04),
                    ROLE_FRAME,
                )
            )
    elif kind == 'table_round_pedestal':
        r = rng.uniform(0.35, 0.6)
        parts.append(cylinder(r, height - top_t, height, sections=24))
        parts.append(
            cylinder(rng.uniform(0.03, 0.06), 0.03, height - top_t, role=ROLE_FRAME, sections=12)
        )
        parts.append(cylinder(rng.uniform(0.22, 0.32), 0.0, 0.03, role=ROLE_FRAME, sections=16))
    elif kind == 'table_round_legs':
        r = rng.uniform(0.35, 0.6)
        parts.append(cylinder(r, height - top_t, height, sections=24))
        n = int(rng.integers(3, 5))
        for i in range(n):
            a = 2 * np.pi * i / n + np.pi / 4
            rr = r * 0.7
            parts.append(
                cylinder(
                    leg_w / 2,
                    0.0,
                    height - top_t,
                    (rr * np.cos(a), rr * np.sin(a)),
                    ROLE_FRAME,
                    sections=8,
                )
            )
    else:  # table_desk with panel sides and a modesty panel
        w, d = rng.uniform(1.0, 1.8), rng.uniform(0.55, 0.8)
        panel = rng.uniform(0.02, 0.04)
        parts.append(box((w, d, top_t), (0, 0, height - top_t / 2)))
        for sx in (-1, 1):
            parts.append(
                box(
                    (panel, d - 0.02, height - top_t),
                    (sx * (w / 2 - panel / 2 - 0.01), 0, (height - top_t) / 2),
                    ROLE_FRAME,
                )
            )
        parts.append(
            box(
                (w - 2 * panel - 0.04, 0.02, 0.4),
                (0, d / 2 - 0.05, height - top_t - 0.2),
                ROLE_FRAME,
            )
        )
        if rng.random() < 0.5:  # drawer block
            bw = rng.uniform(0.35, 0.45)
            parts.append(
                box(
                    (bw, d - 0.06, height - top_t - 0.02),
                    (w / 2 - panel - 0.02 - bw / 2, -0.01, (height - top_t) / 2 + 0.01),
                )
            )
    return _recentre(ObjectModel(1, kind, parts))


def make_bathtub(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['bathtub_built_in', 'bathtub_freestanding', 'bathtub_oval']))
    length, width = rng.uniform(1.4, 1.8), rng.uniform(0.7, 0.85)
    height = rng.uniform(0.5, 0.62)
    wall = rng.uniform(0.05, 0.1)
    z0 = 0.12 if kind == 'bathtub_freestanding' else 0.0
    parts = []
    if kind == 'bathtub_oval':
        parts += _ring(length / 2 - wall / 2, width / 2 - wall / 2, 0.0, height, wall, 16)
        parts.append(box((length * 0.8, width * 0.75, 0.06), (0, 0, 0.03)))
    else:
        parts.append(box((length, width, 0.06), (0, 0, z0 + 0.03)))
        for sy in (-1, 1):
            parts.append(
                box((length, wall, height - z0), (0, sy * (width - wall) / 2, (z0 + height) / 2))
            )
        for sx in (-1, 1):
            parts.append(
                box((wall, width, height - z0), (sx * (length - wall) / 2, 0, (z0 + height) / 2))
            )
        if kind == 'bathtub_freestanding':
            parts += _legs(length / 2 - 0.08, width / 2 - 0.08, z0, 0.05, rng)
    return _recentre(ObjectModel(2, kind, parts))


def make_trashbin(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['trashbin_round', 'trashbin_square', 'trashbin_lidded']))
    height = rng.uniform(0.3, 0.7)
    wall = rng.uniform(0.01, 0.025)
    parts = []
    if kind == 'trashbin_round':
        r = rng.uniform(0.12, 0.22)
        parts += _ring(r, r, 0.0, height, wall, 12)
        parts.append(cylinder(r - wall / 2, 0.0, 0.02, sections=12))
    else:
        w, d = rng.uniform(0.22, 0.45), rng.uniform(0.2, 0.35)
        parts.append(box((w, d, 0.02), (0, 0, 0.01)))
        for sy in (-1, 1):
            parts.append(box((w, wall, height), (0, sy * (d - wall) / 2, height / 2)))
        for sx in (-1, 1):
            parts.append(box((wall, d, height), (sx * (w - wall) / 2, 0, height / 2)))
        if kind == 'trashbin_lidded':
            parts.append(box((w + 0.01, d + 0.01, 0.03), (0, 0, height + 0.015), ROLE_FRAME))
            parts.append(box((0.08, 0.05, 0.02), (0, -d / 2 - 0.025, 0.03), ROLE_FRAME))
    return _recentre(ObjectModel(3, kind, parts))


def make_sofa(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['sofa_straight', 'sofa_l_shaped', 'sofa_armless']))
    length = rng.uniform(1.4, 2.4)
    depth = rng.uniform(0.8, 1.0)
    seat_h = rng.uniform(0.38, 0.46)
    back_h = rng.uniform(0.75, 0.95)
    back_t = rng.uniform(0.15, 0.25)
    arm_w = 0.0 if kind == 'sofa_armless' else rng.uniform(0.1, 0.25)
    arm_h = rng.uniform(0.52, 0.65)
    has_legs = bool(rng.random() < 0.5)
    z0 = rng.uniform(0.08, 0.15) if has_legs else 0.0
    parts = []
    if has_legs:
        parts += _legs(length / 2 - 0.05, depth / 2 - 0.05, z0, rng.uniform(0.03, 0.05), rng)
    parts.append(box((length, depth, seat_h - 0.1 - z0), (0, 0, z0 + (seat_h - 0.1 - z0) / 2)))
    inner = length - 2 * arm_w
    parts.append(box((inner, depth - back_t, 0.1), (0, -back_t / 2, seat_h - 0.05), ROLE_DETAIL))
    parts.append(box((length, back_t, back_h - z0), (0, (depth - back_t) / 2, (z0 + back_h) / 2)))
    if arm_w > 0:
        for sx in (-1, 1):
            parts.append(
                box((arm_w, depth, arm_h - z0), (sx * (length - arm_w) / 2, 0, (z0 + arm_h) / 2))
            )
    if kind == 'sofa_l_shaped':
        ext = rng.uniform(0.6, 1.0)  # chaise extending to the front at one end
        sx = 1 if rng.random() < 0.5 else -1
        cw = rng.uniform(0.7, 0.9)
        x = sx * (length / 2 - cw / 2)
        parts.append(
            box((cw, ext, seat_h - z0), (x, -depth / 2 - ext / 2, z0 + (seat_h - z0) / 2))
        )
        if arm_w > 0:
            parts.append(
                box(
                    (arm_w, ext, arm_h - z0),
                    (sx * (length / 2 - arm_w / 2), -depth / 2 - ext / 2, (z0 + arm_h) / 2),
                )
            )
    return _recentre(ObjectModel(4, kind, parts))


def make_chair(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['chair_four_legs', 'chair_pedestal', 'chair_sled']))
    seat_h = rng.uniform(0.42, 0.5)
    w, d = rng.uniform(0.4, 0.55), rng.uniform(0.4, 0.55)
    seat_t = rng.uniform(0.03, 0.08)
    back_h = rng.uniform(0.35, 0.55)
    back_t = rng.uniform(0.02, 0.06)
    leg = rng.uniform(0.03, 0.05)
    arms = bool(rng.random() < 0.4)
    parts = [box((w, d, seat_t), (0, 0, seat_h - seat_t / 2))]
    if kind == 'chair_four_legs':
        parts += _legs(
            w / 2, d / 2, seat_h - seat_t, leg, rng, round_legs=bool(rng.random() < 0.4)
        )
        if rng.random() < 0.5:  # slatted back: two posts, slats and a top rail
            for sx in (-1, 1):
                parts.append(
                    box(
                        (leg, back_t, back_h),
                        (sx * (w / 2 - leg / 2), d / 2 - back_t / 2, seat_h + back_h / 2),
                        ROLE_FRAME,
                    )
                )
            n = int(rng.integers(2, 5))
            for i in range(n):
                x = -w / 2 + leg + (i + 0.5) * (w - 2 * leg) / n
                parts.append(
                    box(
                        (0.03, back_t * 0.8, back_h * 0.75),
                        (x, d / 2 - back_t / 2, seat_h + back_h * 0.375),
                    )
                )
            parts.append(box((w, back_t, 0.06), (0, d / 2 - back_t / 2, seat_h + back_h - 0.03)))
        else:
            parts.append(box((w, back_t, back_h), (0, d / 2 - back_t / 2, seat_h + back_h / 2)))
    elif kind == 'chair_pedestal':
        base_r = rng.uniform(0.28, 0.34)
        parts.append(
            cylinder(
                rng.uniform(0.025, 0.035), 0.08, seat_h - seat_t, role=ROLE_FRAME, sections=10
            )
        )
        for i in range(5):
            a = 2 * np.pi * i / 5 + np.pi / 2
            c = np.array([np.cos(a), np.sin(a)]) * base_r / 2
            parts.append(box((base_r, 0.04, 0.04), (c[0], c[1], 0.07), ROLE_FRAME, yaw_rad=a))
            tip = np.array([np.cos(a), np.sin(a)]) * (base_r - 0.02)
            parts.append(box((0.04, 0.04, 0.05), (tip[0], tip[1], 0.025), ROLE_FRAME))
        parts.append(box((w * 0.9, back_t, back_h), (0, d / 2 + 0.02, seat_h + 0.05 + back_h / 2)))
        parts.append(box((0.05, 0.04, 0.12), (0, d / 2 + 0.0, seat_h + 0.03), ROLE_FRAME))
    else:  # chair_sled: two tubes along the floor, bent up to the seat
        tube = rng.uniform(0.025, 0.035)
        for sx in (-1, 1):
            x = sx * (w / 2 - tube / 2)
            parts.append(box((tube, d, tube), (x, 0, tube / 2), ROLE_FRAME))
            for sy in (-1, 1):
                parts.append(
                    box(
                        (tube, tube, seat_h - seat_t),
                        (x, sy * (d / 2 - tube / 2), (seat_h - seat_t) / 2),
                        ROLE_FRAME,
                    )
                )
        parts.append(box((w, back_t, back_h), (0, d / 2 - back_t / 2, seat_h + back_h / 2)))
    if arms:
        arm_z = seat_h + rng.uniform(0.18, 0.25)
        for sx in (-1, 1):
            x = sx * (w / 2 + 0.03)
            parts.append(box((0.05, d * 0.8, 0.03), (x, 0, arm_z), ROLE_FRAME))
            parts.append(
                box(
                    (0.03, 0.03, arm_z - seat_h),
                    (x, -d * 0.3, (arm_z + seat_h) / 2 - 0.015),
                    ROLE_FRAME,
                )
            )
    return _recentre(ObjectModel(5, kind, parts))


def make_cabinet(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['cabinet_doors', 'cabinet_drawers', 'cabinet_mixed']))
    w = rng.uniform(0.4, 1.6)
    d = rng.uniform(0.35, 0.6)
    h = rng.uniform(0.5, 2.0) if kind == 'cabinet_doors' else rng.uniform(0.5, 1.2)
    plinth = rng.uniform(0.0, 0.1)
    parts = []
    if plinth > 0.03:
        parts.append(box((w - 0.04, d - 0.04, plinth), (0, 0.01, plinth / 2), ROLE_FRAME))
    else:
        plinth = 0.0
    parts.append(box((w, d - 0.02, h - plinth), (0, 0.01, plinth + (h - plinth) / 2)))
    front_y = -d / 2 + 0.02
    gap = 0.006

    def drawers(z0: float, z1: float, n: int):
        hh = (z1 - z0) / n
        for i in range(n):
            zc = z0 + (i + 0.5) * hh
            parts.append(
                box((w - 2 * gap, 0.02, hh - 2 * gap), (0, front_y - 0.01, zc), ROLE_DETAIL)
            )
            parts.append(
                box(
                    (min(0.15, w * 0.4), 0.025, 0.02),
                    (0, front_y - 0.0325, zc + hh * 0.25),
                    ROLE_FRAME,
                )
            )

    def doors(z0: float, z1: float):
        n = 1 if w < 0.6 else 2
        dw = w / n
        for i in range(n):
            xc = -w / 2 + (i + 0.5) * dw
            parts.append(
                box(
                    (dw - 2 * gap, 0.02, z1 - z0 - 2 * gap),
                    (xc, front_y - 0.01, (z0 + z1) / 2),
                    ROLE_DETAIL,
                )
            )
            hx = xc + (dw / 2 - 0.05) * (1 if i == 0 and n == 2 else -1 if n == 2 else 1)
            parts.append(
                box(
                    (0.02, 0.025, min(0.15, (z1 - z0) * 0.4)),
                    (hx, front_y - 0.0325, z0 + (z1 - z0) * 0.6),
                    ROLE_FRAME,
                )
            )

    if kind == 'cabinet_doors':
        doors(plinth, h)
    elif kind == 'cabinet_drawers':
        drawers(plinth, h, int(rng.integers(2, 6)))
    else:
        split = plinth + (h - plinth) * rng.uniform(0.55, 0.75)
        doors(plinth, split)
        drawers(split, h, int(rng.integers(1, 3)))
    return _recentre(ObjectModel(6, kind, parts))


def make_bookshelf(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    kind = kind or str(rng.choice(['bookshelf_open', 'bookshelf_closed']))
    w = rng.uniform(0.6, 1.2)
    d = rng.uniform(0.25, 0.4)
    h = rng.uniform(0.8, 2.0)
    t = rng.uniform(0.02, 0.03)
    parts = []
    for sx in (-1, 1):
        parts.append(box((t, d, h), (sx * (w - t) / 2, 0, h / 2), ROLE_FRAME))
    n_shelves = int(np.clip(round(h / rng.uniform(0.3, 0.4)), 2, 6))
    levels = np.linspace(0.0, h - t, n_shelves + 1)
    for z in levels:
        parts.append(box((w - 2 * t, d, t), (0, 0, z + t / 2), ROLE_FRAME))
    if kind == 'bookshelf_closed':
        parts.append(box((w, 0.01, h), (0, d / 2 - 0.005, h / 2), ROLE_FRAME))
    fill = rng.uniform(0.3, 0.9)
    for z0, z1 in zip(levels[:-1], levels[1:]):
        x = -w / 2 + t
        space = z1 - z0 - t
        while x < w / 2 - t - 0.05:
            bw = rng.uniform(0.02, 0.06)
            if rng.random() < fill and x + bw < w / 2 - t:
                bh = rng.uniform(0.5, 0.9) * space
                bd = rng.uniform(0.6, 0.95) * (d - 0.02)
                parts.append(
                    box(
                        (bw, bd, bh),
                        (x + bw / 2, (d - 0.02) / 2 - bd / 2 - 0.0, z0 + t + bh / 2),
                        ROLE_DETAIL,
                    )
                )
                x += bw
            else:
                x += rng.uniform(0.05, 0.2)
    return _recentre(ObjectModel(7, kind, parts))


# --- clutter ------------------------------------------------------------------------------------


def make_clutter(rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    """Objects that are none of the eight classes: boxes, floor lamps, potted plants."""
    kind = kind or str(rng.choice(['clutter_box', 'clutter_lamp', 'clutter_plant']))
    parts = []
    if kind == 'clutter_box':
        size = rng.uniform([0.2, 0.2, 0.15], [0.6, 0.5, 0.5])
        parts.append(box(size, (0, 0, size[2] / 2)))
        if rng.random() < 0.4:  # a second box stacked on top
            s2 = size * rng.uniform(0.5, 0.9, 3)
            parts.append(box(s2, (0, 0, size[2] + s2[2] / 2)))
    elif kind == 'clutter_lamp':
        h = rng.uniform(1.2, 1.7)
        parts.append(cylinder(rng.uniform(0.12, 0.18), 0.0, 0.03, role=ROLE_FRAME))
        parts.append(cylinder(0.015, 0.03, h - 0.1, role=ROLE_FRAME, sections=8))
        r = rng.uniform(0.15, 0.25)
        parts.append(cylinder(r, h - 0.25, h))
    else:
        pot_r, pot_h = rng.uniform(0.12, 0.25), rng.uniform(0.2, 0.4)
        parts.append(cylinder(pot_r, 0.0, pot_h, role=ROLE_FRAME))
        r = rng.uniform(0.2, 0.45)
        parts.append(sphere(r, (0, 0, pot_h + r * 0.9), scale_z=rng.uniform(0.8, 1.5)))
    return _recentre(ObjectModel(CLUTTER, kind, parts))


MAKERS = (
    make_display,
    make_table,
    make_bathtub,
    make_trashbin,
    make_sofa,
    make_chair,
    make_cabinet,
    make_bookshelf,
)

# Sub-types of every class (and of the clutter), for tests and documentation.
KINDS = {
    0: ('display_stand', 'display_arm', 'display_floor'),
    1: ('table_rect', 'table_round_pedestal', 'table_round_legs', 'table_desk', 'table_coffee'),
    2: ('bathtub_built_in', 'bathtub_freestanding', 'bathtub_oval'),
    3: ('trashbin_round', 'trashbin_square', 'trashbin_lidded'),
    4: ('sofa_straight', 'sofa_l_shaped', 'sofa_armless'),
    5: ('chair_four_legs', 'chair_pedestal', 'chair_sled'),
    6: ('cabinet_doors', 'cabinet_drawers', 'cabinet_mixed'),
    7: ('bookshelf_open', 'bookshelf_closed'),
    CLUTTER: ('clutter_box', 'clutter_lamp', 'clutter_plant'),
}


def make_object(class_id: int, rng: np.random.Generator, kind: str | None = None) -> ObjectModel:
    """A random model of ``class_id`` (0..7 or ``CLUTTER``), optionally of a given sub-type."""
    if class_id == CLUTTER:
        return make_clutter(rng, kind)
    if not 0 <= class_id < len(MAKERS):
        raise ValueError(f'class_id must be in 0..{len(MAKERS) - 1} or {CLUTTER}, got {class_id}')
    if kind is not None and kind not in KINDS[class_id]:
        raise ValueError(f'kind {kind!r} is not a sub-type of class {class_id}: {KINDS[class_id]}')
    return MAKERS[class_id](rng, kind)


def _recentre(model: ObjectModel) -> ObjectModel:
    """Move the model so its footprint is centred on the origin and its bottom is at z = 0."""
    lo, hi = model.bounds_m
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    for p in model.parts:
        p.vertices = p.vertices + shift
    return model
