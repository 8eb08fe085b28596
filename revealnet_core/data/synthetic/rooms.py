"""
Rooms: floor and walls with door and window gaps, furnished without interpenetration.

The room interior is ``[0, W] x [0, D]`` in the world xy plane with the floor at ``z = 0``; walls
stand outside it (``wall_thickness_m`` thick) and there is no ceiling. Floor objects are placed
against walls (their back to the wall), in corners or free standing with any yaw; their
footprints (yawed rectangles) stay ``margin_m`` apart, inside the room and out of door zones.
Displays may stand on tables and cabinets. Chairs may be grouped around a table.

``shape_variety`` (off by default, so the clean rooms are unchanged) draws the furniture
sub-types of ``furniture.VARIETY_KINDS`` too, up to ``variety_extra_clutter`` more floor clutter
and up to ``variety_tabletop_clutter`` small objects standing on tables, cabinets and shelves.
"""

from dataclasses import dataclass, field

import numpy as np

from revealnet_core.data.synthetic import furniture
from revealnet_core.data.synthetic.furniture import CLUTTER, ObjectModel, Part


@dataclass(frozen=True)
class RoomConfig:
    min_size_m: float = 3.0  # room side lengths are drawn from [min, max]
    max_size_m: float = 8.0
    min_height_m: float = 2.4
    max_height_m: float = 2.9
    wall_thickness_m: float = 0.1
    min_objects: int = 4  # objects of the eight classes
    max_objects: int = 15
    max_clutter: int = 3  # extra non-class objects
    margin_m: float = 0.03  # minimum gap between footprints
    max_object_height_m: float = 2.0
    shape_variety: bool = False  # more sub-types and clutter (module docstring)
    variety_extra_clutter: int = 3  # with shape_variety: more floor clutter, at most
    variety_tabletop_clutter: int = 4  # with shape_variety: small objects on supports, at most


# Class weights per room type (display, table, bathtub, trashbin, sofa, chair, cabinet, shelf).
ROOM_TYPES = {
    'office': (3.0, 3.0, 0.0, 1.5, 0.5, 4.0, 2.0, 1.5),
    'living': (1.5, 2.0, 0.0, 1.0, 3.0, 2.5, 2.0, 1.5),
    'bedroom': (0.8, 1.0, 0.0, 1.0, 0.8, 1.5, 3.0, 1.5),
    'bathroom': (0.0, 0.3, 3.0, 2.0, 0.0, 0.3, 2.5, 0.5),
    'storage': (0.5, 1.0, 0.3, 1.5, 0.5, 1.0, 3.0, 3.0),
}


@dataclass
class Footprint:
    """A yawed rectangle in the xy plane: centre ``(2,)``, half extents ``(2,)``, yaw in rad."""

    center: np.ndarray
    half: np.ndarray
    yaw_rad: float

    def to_world(self, local_xy: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` in the rectangle's frame (m, yawed about its centre) -> world."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        R = np.array([[c, -s], [s, c]])
        return np.asarray(local_xy) @ R.T + self.center

    def corners(self) -> np.ndarray:
        return self.to_world(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * self.half)

    def axes(self) -> np.ndarray:
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        return np.array([[c, s], [-s, c]])

    def contains(self, points_xy: np.ndarray, inflate_m: float = 0.0) -> np.ndarray:
        """``(N,)`` bool: points ``(N, 2)`` inside the rectangle grown by ``inflate_m``."""
        local = (np.asarray(points_xy) - self.center) @ self.axes().T
        return np.all(np.abs(local) <= self.half + inflate_m, axis=-1)


def footprints_overlap(a: Footprint, b: Footprint, margin_m: float = 0.0) -> bool:
    """Separating-axis test of two yawed rectangles, each grown by ``margin_m / 2``."""
    ca, cb = a.corners(), b.corners()
    for axis in np.concatenate([a.axes(), b.axes()]):
        pa, pb = ca @ axis, cb @ axis
        if pa.max() + margin_m <= pb.min() or pb.max() + margin_m <= pa.min():
            return False
    return True


@dataclass
class PlacedObject:
    """A model moved into the room (``model`` is in world coordinates)."""

    model: ObjectModel
    footprint: Footprint
    supported_by: int = -1  # index of the object it stands on, or -1
    carries: list[int] = field(default_factory=list)


@dataclass
class Room:
    size_m: tuple[float, float]  # interior (W, D)
    height_m: float
    room_type: str
    structure: list[Part]  # floor and walls, world frame
    door_zones: list[Footprint]
    objects: list[PlacedObject]

    @property
    def bounds_m(self) -> np.ndarray:
        """``(2, 3)`` box around floor and walls."""
        v = np.concatenate([p.vertices for p in self.structure])
        return np.stack([v.min(0), v.max(0)])


def yaw_transform(yaw_rad: float, position) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = position
    return T


def _walls(rng, W: float, D: float, H: float, t: float) -> tuple[list[Part], list[Footprint]]:
    """Four walls with a door in one of them and 0-3 windows; returns parts and door zones."""
    parts = [furniture.box_from_bounds((-t, -t, -0.05), (W + t, D + t, 0.0))]
    # Walls: (start xy, direction, length, outward normal); along-wall coordinate s in [0, L].
    walls = [
        ((0.0, 0.0), (1, 0), W, (0, -1)),
        ((W, 0.0), (0, 1), D, (1, 0)),
        ((W, D), (-1, 0), W, (0, 1)),
        ((0.0, D), (0, -1), D, (-1, 0)),
    ]
    door_wall = int(rng.integers(4))
    n_windows = int(rng.integers(0, 4))
    window_walls = rng.choice(4, size=n_windows, replace=True)
    zones = []
    for w, (start, direction, length, normal) in enumerate(walls):
        openings = []  # (s0, s1, z0, z1)
        if w == door_wall:
            dw = rng.uniform(0.8, 1.0)
            s0 = rng.uniform(0.3, length - dw - 0.3)
            openings.append((s0, s0 + dw, 0.0, rng.uniform(2.0, min(2.2, H - 0.1))))
        for _ in range(int(np.sum(window_walls == w))):
            ww = rng.uniform(0.8, 1.6)
            if length - ww - 0.6 <= 0.3:
                continue
            s0 = rng.uniform(0.3, length - ww - 0.3)
            if all(s0 + ww + 0.2 < a or s0 > b + 0.2 for a, b, _, _ in openings):
                openings.append((s0, s0 + ww, rng.uniform(0.8, 1.0), rng.uniform(2.0, H - 0.2)))
        openings.sort()
        start, direction, normal = np.array(start), np.array(direction), np.array(normal)

        def seg(s0, s1, z0, z1, start=start, direction=direction, normal=normal, length=length):
            # Wall piece from s0 to s1 (extended over the corners at the wall ends).
            a = start + direction * (s0 - (t if s0 <= 0 else 0.0))
            b = start + direction * (s1 + (t if s1 >= length else 0.0)) + normal * t
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            parts.append(furniture.box_from_bounds((lo[0], lo[1], z0), (hi[0], hi[1], z1)))

        s = 0.0
        for s0, s1, z0, z1 in openings:
            seg(s, s0, 0.0, H)
            if z0 > 0:
                seg(s0, s1, 0.0, z0)
            seg(s0, s1, z1, H)
            s = s1
            if z0 == 0.0:  # a door: keep the floor in front of it free
                mid = start + direction * (s0 + s1) / 2 - normal * 0.45
                half = np.abs(direction) * (s1 - s0) / 2 + np.abs(normal) * 0.45
                zones.append(Footprint(mid, half + 0.05, 0.0))
        seg(s, length, 0.0, H)
    return parts, zones


def make_room(
    rng: np.random.Generator, config: RoomConfig = RoomConfig(), room_type: str | None = None
) -> Room:
    """A random furnished room (see the module docstring)."""
    if not 0 < config.min_size_m <= config.max_size_m:
        raise ValueError(
            f'room sizes must satisfy 0 < min <= max, got {config.min_size_m}, {config.max_size_m}'
        )
    if room_type is not None and room_type not in ROOM_TYPES:
        raise ValueError(f'room_type must be one of {sorted(ROOM_TYPES)}, got {room_type!r}')
    room_type = room_type or str(rng.choice(sorted(ROOM_TYPES)))
    W = float(rng.uniform(config.min_size_m, config.max_size_m))
    D = float(rng.uniform(config.min_size_m, config.max_size_m))
    H = float(rng.uniform(config.min_height_m, config.max_height_m))
    structure, zones = _walls(rng, W, D, H, config.wall_thickness_m)
    room = Room((W, D), H, room_type, structure, zones, [])
    weights = np.asarray(ROOM_TYPES[room_type], np.float64)
    weights /= weights.sum()
    area_cap = int(np.clip(W * D / 1.5, config.min_objects, config.max_objects))
    n_target = int(rng.integers(config.min_objects, area_cap + 1))
    extra = config.variety_extra_clutter if config.shape_variety else 0
    n_clutter = int(rng.integers(0, config.max_clutter + extra + 1))
    n_class, attempts = 0, 0
    while n_class < n_target and attempts < 4 * n_target + 10:
        attempts += 1
        class_id = int(rng.choice(len(weights), p=weights))
        if class_id == 0 and rng.random() < 0.75 and _place_on_support(rng, room, config):
            n_class += 1
            continue
        kind = 'display_floor' if class_id == 0 else None
        model = furniture.make_object(class_id, rng, kind, variety=config.shape_variety)
        index = _place_on_floor(rng, room, config, model)
        if index is None:
            continue
        n_class += 1
        if class_id == 1 and rng.random() < 0.5 and n_class < n_target:
            n_class += _chairs_around(rng, room, config, index, n_target - n_class)
    for _ in range(n_clutter):
        clutter = furniture.make_object(CLUTTER, rng, variety=config.shape_variety)
        _place_on_floor(rng, room, config, clutter)
    if config.shape_variety:
        for _ in range(int(rng.integers(0, config.variety_tabletop_clutter + 1))):
            _place_clutter_on_support(rng, room)
    return room


def _fits(room: Room, fp: Footprint, config: RoomConfig) -> bool:
    W, D = room.size_m
    c = fp.corners()
    if c.min() < 0.0 or c[:, 0].max() > W or c[:, 1].max() > D:
        return False
    if any(footprints_overlap(fp, z) for z in room.door_zones):
        return False
    return not any(
        o.supported_by < 0 and footprints_overlap(fp, o.footprint, config.margin_m)
        for o in room.objects
    )


def _add(room: Room, model: ObjectModel, yaw: float, position, supported_by: int = -1) -> int:
    lo, hi = model.bounds_m
    fp = Footprint(np.asarray(position[:2], np.float64), (hi[:2] - lo[:2]) / 2, float(yaw))
    room.objects.append(
        PlacedObject(model.transformed(yaw_transform(yaw, position)), fp, supported_by)
    )
    if supported_by >= 0:
        room.objects[supported_by].carries.append(len(room.objects) - 1)
    return len(room.objects) - 1


def _place_on_floor(
    rng, room: Room, config: RoomConfig, model: ObjectModel, tries: int = 30
) -> int | None:
    if model.top_z_m > config.max_object_height_m:
        return None
    W, D = room.size_m
    lo, hi = model.bounds_m
    half = (hi[:2] - lo[:2]) / 2
    walls = [((0, -1), 'y', 0.0), ((1, 0), 'x', W), ((0, 1), 'y', D), ((-1, 0), 'x', 0.0)]
    for _ in range(tries):
        mode = rng.choice(['wall', 'corner', 'free'], p=[0.45, 0.15, 0.4])
        if mode == 'free':
            yaw = rng.uniform(-np.pi, np.pi)
            r = float(np.linalg.norm(half))
            pos = np.array([rng.uniform(r, max(r, W - r)), rng.uniform(r, max(r, D - r))])
        else:
            (ox, oy), _, _ = walls[int(rng.integers(4))]
            yaw = float(np.arctan2(-ox, oy)) + rng.normal(0.0, 0.03)
            gap = rng.uniform(0.01, 0.06) + half[1]
            along_len = W if ox == 0 else D
            if mode == 'corner':
                s = half[0] + 0.02 if rng.random() < 0.5 else along_len - half[0] - 0.02
            else:
                s = rng.uniform(half[0], max(half[0], along_len - half[0]))
            if ox == 0:
                pos = np.array([s, gap if oy < 0 else D - gap])
            else:
                pos = np.array([gap if ox < 0 else W - gap, s])
        fp = Footprint(pos, half, float(yaw))
        if _fits(room, fp, config):
            return _add(room, model, float(yaw), (pos[0], pos[1], 0.0))
    return None


def _slack_on_top(
    parent: PlacedObject, model: ObjectModel
) -> tuple[np.ndarray, np.ndarray] | None:
    """
    ``(half, slack)`` of ``model`` standing on ``parent``'s top: the half extents ``(2,)`` of its
    xy bounds and how far ``(2,)`` its centre may move from the top's centre (m, in the parent's
    frame) keeping 2 cm from the edges (a round top counts 70 % of its half extents); None where
    it does not fit.
    """
    lo, hi = model.bounds_m
    half = (hi[:2] - lo[:2]) / 2
    room_half = parent.footprint.half * (0.7 if 'round' in parent.model.kind else 1.0)
    slack = room_half - half - 0.02
    if np.any(slack < 0):
        return None
    return half, slack


def _place_on_support(rng, room: Room, config: RoomConfig) -> bool:
    """Put a monitor on a free desk, table or low cabinet, facing the same way."""
    candidates = [
        i
        for i, o in enumerate(room.objects)
        if o.supported_by < 0
        and not o.carries
        and o.model.class_id in (1, 6)
        and 0.4 < o.model.top_z_m < 1.2
        and o.model.kind not in ('table_round_legs', 'cabinet_open')  # open: door in front
    ]
    if not candidates:
        return False
    parent_index = int(candidates[int(rng.integers(len(candidates)))])
    parent = room.objects[parent_index]
    if config.shape_variety:
        kinds = ['display_stand', 'display_arm', 'display_dual', 'display_curved']
        kind = str(rng.choice(kinds, p=[0.4, 0.3, 0.15, 0.15]))
    else:
        kind = 'display_stand' if rng.random() < 0.6 else 'display_arm'
    model = furniture.make_object(0, rng, kind)
    fit = _slack_on_top(parent, model)
    if fit is None:
        return False
    slack = fit[1]
    local = np.array([rng.uniform(-slack[0], slack[0]), rng.uniform(0.0, slack[1])])
    pos = parent.footprint.to_world(local)
    _add(
        room,
        model,
        parent.footprint.yaw_rad,
        (pos[0], pos[1], parent.model.top_z_m + 0.002),
        supported_by=parent_index,
    )
    return True


def _place_clutter_on_support(rng, room: Room, tries: int = 10) -> bool:
    """
    Put a small object (``furniture.TABLETOP_CLUTTER``) on a table, cabinet or shelf top, clear
    of what already stands there.
    """
    candidates = [
        i
        for i, o in enumerate(room.objects)
        if o.supported_by < 0
        and o.model.class_id in (1, 6, 7)
        and 0.3 < o.model.top_z_m < 1.3
        # Not on the rails' ends of a ladder shelf or above an open cabinet's door.
        and o.model.kind not in ('bookshelf_ladder', 'cabinet_open')
    ]
    if not candidates:
        return False
    parent_index = int(candidates[int(rng.integers(len(candidates)))])
    parent = room.objects[parent_index]
    kind = str(rng.choice(list(furniture.TABLETOP_CLUTTER)))
    model = furniture.make_object(CLUTTER, rng, kind)
    fit = _slack_on_top(parent, model)
    if fit is None:
        return False
    half, slack = fit
    for _ in range(tries):
        local = rng.uniform(-slack, slack)
        yaw = parent.footprint.yaw_rad + rng.uniform(-np.pi, np.pi)
        fp = Footprint(parent.footprint.to_world(local), half, yaw)
        # Rotated, the footprint may reach out of the top: keep its corners on the parent.
        corners = fp.corners()
        if 'round' in parent.model.kind:
            r = float(parent.footprint.half.min()) - 0.01
            on_top = np.linalg.norm(corners - parent.footprint.center, axis=1).max() <= r
        else:
            on_top = parent.footprint.contains(corners, -0.01).all()
        if not on_top:
            continue
        if any(footprints_overlap(fp, room.objects[j].footprint, 0.02) for j in parent.carries):
            continue
        top = parent.model.top_z_m + 0.002
        _add(room, model, yaw, (fp.center[0], fp.center[1], top), supported_by=parent_index)
        return True
    return False


def _chairs_around(rng, room: Room, config: RoomConfig, table_index: int, budget: int) -> int:
    """Place up to ``budget`` chairs at the sides of a table, facing it."""
    table = room.objects[table_index].footprint
    added = 0
    sides = rng.permutation(4)[: int(rng.integers(1, 5))]
    for side in sides:
        if added >= budget:
            break
        chair = furniture.make_object(5, rng)
        lo, hi = chair.bounds_m
        half = (hi[:2] - lo[:2]) / 2
        d_local = [np.array([0, -1]), np.array([1, 0]), np.array([0, 1]), np.array([-1, 0])][side]
        R = np.array(
            [
                [np.cos(table.yaw_rad), -np.sin(table.yaw_rad)],
                [np.sin(table.yaw_rad), np.cos(table.yaw_rad)],
            ]
        )
        d = R @ d_local
        reach = float(np.abs(d_local) @ table.half) + half[1] + rng.uniform(0.05, 0.2)
        pos = table.center + d * reach
        yaw = float(np.arctan2(-d[0], d[1]))  # the chair's front (-y) faces the table
        fp = Footprint(pos, half, yaw)
        if _fits(room, fp, config):
            _add(room, chair, yaw, (pos[0], pos[1], 0.0))
            added += 1
    return added
