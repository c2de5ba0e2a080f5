"""Furnished rectangular rooms for the synthetic generator: layout, seats, free space, path planning, surface points.

Rooms are built in a *room frame* (metres, z up, floor at z = 0, floor rectangle [0, Lx] x [0, Ly]); the generator
moves the finished episode into the world with a rigid map about z (``Room.transformed``). Furniture is a set of
oriented boxes (yaw about z). A box's footprint is its (x, y) rectangle; people keep ``clearance`` metres away from
every footprint and from the walls, and paths are planned on the visibility graph of the inflated footprints.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field, replace

import numpy as np

FURNITURE_TYPES = ("chair", "sofa", "table", "cabinet")


@dataclass(eq=False)
class Box:
    """One furniture box: ``center`` (3,) of the volume, full ``size`` (3,) along its own x, y, z, ``yaw`` about z.

    ``type`` is the furniture type ("chair", "sofa", "table", "cabinet"), ``part`` the piece ("seat", "back", "arm",
    "top", "body") and ``item`` the index of the piece of furniture it belongs to.
    """

    type: str
    part: str
    item: int
    center: np.ndarray
    size: np.ndarray
    yaw: float


@dataclass(eq=False)
class Seat:
    """A place to sit: ``position`` (3,) is the point of the seat surface under the sitter's pelvis, ``yaw`` the
    heading a seated person faces (radians about z, 0 = +x), ``height`` the seat surface above the floor.
    ``free_front`` says whether the floor in front of it is free (needed to sit down or stand up there)."""

    type: str
    item: int
    position: np.ndarray
    yaw: float
    height: float
    free_front: bool


@dataclass
class Room:
    """A rectangular room. In the room frame the floor spans [0, Lx] x [0, Ly] at z = 0; ``world_R``, ``world_t``
    map room -> world (``p_world = world_R @ p_room + world_t``); boxes and seats are stored in the frame the room
    object is in (``frame``: "room" or "world")."""

    size: np.ndarray  # (2,) Lx, Ly
    wall_height: float
    boxes: list[Box] = field(default_factory=list)
    seats: list[Seat] = field(default_factory=list)
    floor_z: float = 0.0
    world_R: np.ndarray = field(default_factory=lambda: np.eye(3))
    world_t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: str = "room"

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) floor corners in this object's frame."""
        lx, ly = self.size
        c = np.array([[0.0, 0.0, 0.0], [lx, 0.0, 0.0], [lx, ly, 0.0], [0.0, ly, 0.0]])
        if self.frame == "room":
            return c
        return c @ self.world_R.T + self.world_t

    def transformed(self) -> Room:
        """This room (in the room frame) with its boxes and seats moved into the world frame."""
        if self.frame != "room":
            raise ValueError("Room.transformed: room is already in the world frame")
        R, t = self.world_R, self.world_t
        dyaw = float(np.arctan2(R[1, 0], R[0, 0]))
        boxes = [replace(b, center=R @ b.center + t, yaw=_wrap(b.yaw + dyaw)) for b in self.boxes]
        seats = [replace(s, position=R @ s.position + t, yaw=_wrap(s.yaw + dyaw)) for s in self.seats]
        return replace(self, boxes=boxes, seats=seats, floor_z=float(t[2]), frame="world")

    # ---- free space (room frame) ---------------------------------------------------------------------------------

    def footprint_arrays(self, exclude_items=()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (M, 2), half sizes (M, 2) and yaws (M,) of the box footprints, without the given items."""
        bs = [b for b in self.boxes if b.item not in exclude_items]
        if not bs:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
        return (
            np.array([b.center[:2] for b in bs]),
            np.array([b.size[:2] / 2 for b in bs]),
            np.array([b.yaw for b in bs]),
        )

    def furniture_distance(self, xy, exclude_items=()) -> np.ndarray:
        """Horizontal distance (...,) from points (..., 2) to the nearest furniture footprint (inf if none)."""
        xy = np.asarray(xy, np.float64)
        c, h, yaw = self.footprint_arrays(exclude_items)
        if len(c) == 0:
            return np.full(xy.shape[:-1], np.inf)
        local = _to_local(xy[..., None, :], c, yaw)
        d = np.linalg.norm(np.maximum(np.abs(local) - h, 0.0), axis=-1)
        return d.min(axis=-1)

    def wall_distance(self, xy) -> np.ndarray:
        xy = np.asarray(xy, np.float64)
        dx = np.minimum(xy[..., 0], self.size[0] - xy[..., 0])
        return np.minimum(dx, np.minimum(xy[..., 1], self.size[1] - xy[..., 1]))

    def is_free(self, xy, clearance: float, exclude_items=()) -> np.ndarray:
        """Whether points (..., 2) are at least ``clearance`` from every wall and furniture footprint."""
        return (self.wall_distance(xy) >= clearance) & (self.furniture_distance(xy, exclude_items) >= clearance)

    def sample_free(self, rng: np.random.Generator, clearance: float, tries: int = 200) -> np.ndarray | None:
        """A uniformly drawn free point (2,), or None when ``tries`` draws all failed."""
        pts = rng.uniform([0.0, 0.0], self.size, size=(tries, 2))
        ok = np.flatnonzero(self.is_free(pts, clearance))
        return pts[ok[0]] if len(ok) else None

    # ---- path planning -------------------------------------------------------------------------------------------

    def plan_path(self, start, goal, clearance: float, exclude_items=()) -> np.ndarray | None:
        """Shortest collision-free polyline (K, 2) from ``start`` to ``goal`` keeping ``clearance`` from furniture and
        walls (visibility graph on the corners of the inflated footprints), or None if there is none."""
        start = np.asarray(start, np.float64)
        goal = np.asarray(goal, np.float64)
        c, h, yaw = self.footprint_arrays(exclude_items)
        corner_sign = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)
        margin = clearance + 0.08
        corners = (h[:, None, :] + margin) * corner_sign  # (M, 4, 2) local
        cw = _to_world(corners, c[:, None, :], yaw[:, None]).reshape(-1, 2) if len(c) else np.zeros((0, 2))
        if len(cw):
            cw = cw[self.is_free(cw, clearance - 1e-6, exclude_items)]
        nodes = np.concatenate([start[None], goal[None], cw], axis=0)
        n = len(nodes)
        a = np.repeat(nodes[:, None, :], n, axis=1)
        b = np.repeat(nodes[None, :, :], n, axis=0)
        ok = ~_segments_hit_boxes(a.reshape(-1, 2), b.reshape(-1, 2), c, h + clearance, yaw).reshape(n, n)
        ok &= (self.wall_distance(nodes) >= clearance - 1e-6)[:, None] & (self.wall_distance(nodes) >= clearance - 1e-6)
        cost = np.linalg.norm(a - b, axis=-1)
        dist = np.full(n, np.inf)
        prev = np.full(n, -1)
        dist[0] = 0.0
        heap = [(0.0, 0)]
        while heap:
            d, i = heapq.heappop(heap)
            if d > dist[i]:
                continue
            if i == 1:
                break
            for j in np.flatnonzero(ok[i]):
                nd = d + cost[i, j]
                if nd < dist[j] - 1e-12:
                    dist[j] = nd
                    prev[j] = i
                    heapq.heappush(heap, (nd, int(j)))
        if not np.isfinite(dist[1]):
            return None
        path = [1]
        while path[-1] != 0:
            path.append(int(prev[path[-1]]))
        return nodes[path[::-1]]

    # ---- surface points ------------------------------------------------------------------------------------------

    def sample_points(self, rng: np.random.Generator, n: int, furniture_weight: float, noise_m: float) -> np.ndarray:
        """``n`` points (n, 3) float32 sampled on the floor, the walls and the furniture boxes (tops and sides), area
        weighted (furniture areas weighted by ``furniture_weight``), with Gaussian noise ``noise_m``; room frame."""
        lx, ly = self.size
        hz = self.wall_height
        # rectangles: centre, half-axis u, half-axis v
        rects = [
            (np.array([lx / 2, ly / 2, 0.0]), np.array([lx / 2, 0, 0]), np.array([0, ly / 2, 0]), 1.0, True),
            (np.array([lx / 2, 0.0, hz / 2]), np.array([lx / 2, 0, 0]), np.array([0, 0, hz / 2]), 1.0, False),
            (np.array([lx / 2, ly, hz / 2]), np.array([lx / 2, 0, 0]), np.array([0, 0, hz / 2]), 1.0, False),
            (np.array([0.0, ly / 2, hz / 2]), np.array([0, ly / 2, 0]), np.array([0, 0, hz / 2]), 1.0, False),
            (np.array([lx, ly / 2, hz / 2]), np.array([0, ly / 2, 0]), np.array([0, 0, hz / 2]), 1.0, False),
        ]
        for b in self.boxes:
            cy, sy = np.cos(b.yaw), np.sin(b.yaw)
            ex = np.array([cy, sy, 0.0]) * b.size[0] / 2
            ey = np.array([-sy, cy, 0.0]) * b.size[1] / 2
            ez = np.array([0.0, 0.0, b.size[2] / 2])
            w = furniture_weight
            rects.append((b.center + ez, ex, ey, w, False))  # top
            for sgn in (1.0, -1.0):
                rects.append((b.center + sgn * ex, ey, ez, w, False))
                rects.append((b.center + sgn * ey, ex, ez, w, False))
        centers = np.array([r[0] for r in rects])
        us = np.array([r[1] for r in rects])
        vs = np.array([r[2] for r in rects])
        area = 4 * np.linalg.norm(us, axis=1) * np.linalg.norm(vs, axis=1) * np.array([r[3] for r in rects])
        counts = rng.multinomial(n, area / area.sum())
        # the floor under furniture is hidden: draw floor points until enough of them are outside the footprints
        floor_need = int(counts[0])
        floor_pts = np.zeros((0, 3))
        for _ in range(20):
            if len(floor_pts) >= floor_need:
                break
            cand = rng.uniform([0.0, 0.0], [lx, ly], size=(2 * floor_need + 16, 2))
            cand = cand[self.furniture_distance(cand) > 0.0]
            floor_pts = np.concatenate([floor_pts, np.c_[cand, np.zeros(len(cand))]])
        floor_pts = floor_pts[:floor_need]
        idx = np.repeat(np.arange(1, len(rects)), counts[1:])
        uv = rng.uniform(-1.0, 1.0, size=(len(idx), 2))
        other = centers[idx] + uv[:, :1] * us[idx] + uv[:, 1:] * vs[idx]
        pts = np.concatenate([floor_pts, other])
        if len(pts) < n:  # floor rejection ran out of tries (a room filled with furniture): top up on the walls
            extra = n - len(pts)
            k = rng.integers(1, 5, size=extra)
            uv = rng.uniform(-1.0, 1.0, size=(extra, 2))
            pts = np.concatenate([pts, centers[k] + uv[:, :1] * us[k] + uv[:, 1:] * vs[k]])
        pts = pts + rng.normal(0.0, noise_m, size=pts.shape)
        return pts[rng.permutation(len(pts))].astype(np.float32)


# ---- geometry helpers -------------------------------------------------------------------------------------------


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _to_local(xy, c, yaw):
    d = xy - c
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([cy * d[..., 0] + sy * d[..., 1], -sy * d[..., 0] + cy * d[..., 1]], axis=-1)


def _to_world(local, c, yaw):
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([cy * local[..., 0] - sy * local[..., 1], sy * local[..., 0] + cy * local[..., 1]], axis=-1) + c


def _segments_hit_boxes(p0, p1, c, h, yaw) -> np.ndarray:
    """Whether each segment p0[i] -> p1[i] (S, 2) crosses the interior of any box (M) (slab test)."""
    if len(c) == 0:
        return np.zeros(len(p0), bool)
    a = _to_local(p0[:, None, :], c, yaw)  # (S, M, 2)
    b = _to_local(p1[:, None, :], c, yaw)
    d = b - a
    eps = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(d) < eps, eps, d)
        t1 = (-h - a) * inv
        t2 = (h - a) * inv
    tmin = np.minimum(t1, t2).max(axis=-1)
    tmax = np.maximum(t1, t2).min(axis=-1)
    hit = (tmin < tmax - 1e-9) & (tmax > 1e-9) & (tmin < 1 - 1e-9)
    return hit.any(axis=-1)


def _obb_overlap(c1, h1, y1, c2, h2, y2) -> bool:
    """2D oriented rectangles overlap (separating axis test)."""
    axes = [np.array([np.cos(y), np.sin(y)]) for y in (y1, y1 + np.pi / 2, y2, y2 + np.pi / 2)]
    r1 = [np.array([np.cos(y1), np.sin(y1)]) * h1[0], np.array([-np.sin(y1), np.cos(y1)]) * h1[1]]
    r2 = [np.array([np.cos(y2), np.sin(y2)]) * h2[0], np.array([-np.sin(y2), np.cos(y2)]) * h2[1]]
    d = c2 - c1
    for ax in axes:
        e1 = abs(r1[0] @ ax) + abs(r1[1] @ ax)
        e2 = abs(r2[0] @ ax) + abs(r2[1] @ ax)
        if abs(d @ ax) > e1 + e2:
            return False
    return True


# ---- layout -----------------------------------------------------------------------------------------------------


class _Layout:
    def __init__(self, size: np.ndarray):
        self.size = size
        self.boxes: list[Box] = []
        self.seats: list[Seat] = []
        self.footprints: list[tuple[np.ndarray, np.ndarray, float]] = []  # with a small gap
        self.items = 0

    def fits(self, c, h, yaw, gap=0.05) -> bool:
        local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * h
        corners = _to_world(local, c, yaw)
        if corners.min() < -1e-9 or np.any(corners > self.size + 1e-9):
            return False
        return not any(_obb_overlap(c, h + gap, yaw, fc, fh, fy) for fc, fh, fy in self.footprints)

    def add(self, type_: str, c, yaw, parts, seats=(), keepout=None) -> None:
        """parts: (part, local centre (3,), size (3,)); seats: (local xy (2,), height); keepout: extra footprint."""
        item = self.items
        self.items += 1
        cy, sy = np.cos(yaw), np.sin(yaw)
        rot = np.array([[cy, -sy], [sy, cy]])
        for part, lc, size in parts:
            center = np.array([*(c + rot @ lc[:2]), lc[2]])
            self.boxes.append(Box(type_, part, item, center, np.asarray(size, np.float64), float(_wrap(yaw))))
        for lxy, height in seats:
            pos = np.array([*(c + rot @ np.asarray(lxy)), height])
            self.seats.append(Seat(type_, item, pos, float(_wrap(yaw)), float(height), False))
        self.footprints.append((np.asarray(c, np.float64), self._half_extent(parts), yaw))
        if keepout is not None:
            self.footprints.append(keepout)

    @staticmethod
    def _half_extent(parts) -> np.ndarray:
        lo = np.min([np.asarray(lc[:2]) - np.asarray(s[:2]) / 2 for _, lc, s in parts], axis=0)
        hi = np.max([np.asarray(lc[:2]) + np.asarray(s[:2]) / 2 for _, lc, s in parts], axis=0)
        return np.maximum(np.abs(lo), np.abs(hi))


def _chair_parts(rng):
    d = rng.uniform(0.42, 0.52)
    w = rng.uniform(0.42, 0.52)
    hs = rng.uniform(0.43, 0.49)
    hb = rng.uniform(0.38, 0.5)
    parts = [
        ("seat", np.array([0.0, 0.0, hs / 2]), (d, w, hs)),
        ("back", np.array([-d / 2 + 0.03, 0.0, hs + hb / 2]), (0.06, w, hb)),
    ]
    seat_xy = np.array([-d / 2 + 0.06 + 0.16, 0.0])
    return parts, [(seat_xy, hs)], d


def _wall_pose(rng, size, depth, width):
    """Centre and yaw of a piece of furniture of footprint (depth, width) standing against a random wall."""
    wall = int(rng.integers(4))
    lx, ly = size
    if wall == 0:  # y = 0, facing +y
        return np.array([rng.uniform(width / 2, lx - width / 2), depth / 2]), np.pi / 2
    if wall == 1:  # y = ly, facing -y
        return np.array([rng.uniform(width / 2, lx - width / 2), ly - depth / 2]), -np.pi / 2
    if wall == 2:  # x = 0, facing +x
        return np.array([depth / 2, rng.uniform(width / 2, ly - width / 2)]), 0.0
    return np.array([lx - depth / 2, rng.uniform(width / 2, ly - width / 2)]), np.pi


def generate_room(rng: np.random.Generator, size_range, wall_height_range, min_free_seats: int = 0,
                  min_seats: int = 0) -> Room:
    """A random furnished room in the room frame (see module docstring).

    ``min_free_seats``: at least that many seats with a free floor in front; ``min_seats``: at least that many seats.
    """
    for _attempt in range(50):
        size = rng.uniform(size_range[0], size_range[1], size=2)
        lay = _Layout(size)
        area = size[0] * size[1]
        # cabinets against the walls
        for _ in range(int(rng.integers(0, 3))):
            depth, width = rng.uniform(0.35, 0.6), rng.uniform(0.6, 1.6)
            height = rng.uniform(0.8, 2.0)
            for _t in range(10):
                c, yaw = _wall_pose(rng, size, depth, width)
                if lay.fits(c, np.array([depth, width]) / 2, yaw):
                    lay.add("cabinet", c, yaw, [("body", np.array([0.0, 0.0, height / 2]), (depth, width, height))])
                    break
        # a sofa against a wall
        if area > 12.0 and rng.random() < 0.6:
            depth, width = rng.uniform(0.8, 0.95), rng.uniform(1.6, 2.2)
            hs, hb, arm = rng.uniform(0.40, 0.46), rng.uniform(0.78, 0.92), 0.16
            for _t in range(10):
                c, yaw = _wall_pose(rng, size, depth, width)
                if lay.fits(c, np.array([depth, width]) / 2, yaw):
                    inner = width - 2 * arm
                    parts = [
                        ("seat", np.array([0.05, 0.0, hs / 2]), (depth - 0.1, inner, hs)),
                        ("back", np.array([-depth / 2 + 0.1, 0.0, hb / 2]), (0.2, width, hb)),
                        ("arm", np.array([0.0, width / 2 - arm / 2, 0.31]), (depth, arm, 0.62)),
                        ("arm", np.array([0.0, -width / 2 + arm / 2, 0.31]), (depth, arm, 0.62)),
                    ]
                    n_places = 3 if inner > 1.5 else 2
                    ys = (np.arange(n_places) - (n_places - 1) / 2) * inner / n_places
                    seats = [(np.array([-depth / 2 + 0.2 + 0.17, y]), hs) for y in ys]
                    lay.add("sofa", c, yaw, parts, seats)
                    break
        # a table with chairs around it
        if rng.random() < 0.7:
            tl, tw, th = rng.uniform(0.8, 1.8), rng.uniform(0.7, 1.0), rng.uniform(0.72, 0.76)
            half = np.array([tl, tw]) / 2
            for _t in range(20):
                c = rng.uniform(half + 0.9, size - half - 0.9) if np.all(size - 2 * half - 1.8 > 0) else None
                if c is None:
                    break
                yaw = float(rng.choice([0.0, np.pi / 2]) + rng.normal(0, 0.05))
                if not lay.fits(c, half + 0.55, yaw, gap=0.0):
                    continue
                lay.add("table", c, yaw, [("top", np.array([0.0, 0.0, th - 0.02]), (tl, tw, 0.04)),
                                          ("body", np.array([0.0, 0.0, (th - 0.04) / 2]), (0.1, 0.1, th - 0.04))])
                slots = [(np.array([0.0, tw / 2 + 0.3]), -np.pi / 2), (np.array([0.0, -tw / 2 - 0.3]), np.pi / 2),
                         (np.array([tl / 2 + 0.3, 0.0]), np.pi), (np.array([-tl / 2 - 0.3, 0.0]), 0.0)]
                if tl > 1.3:
                    slots += [(np.array([tl / 4, tw / 2 + 0.3]), -np.pi / 2),
                              (np.array([-tl / 4, -tw / 2 - 0.3]), np.pi / 2)]
                for k in rng.permutation(len(slots))[: int(rng.integers(0, 5))]:
                    lxy, cyaw = slots[k]
                    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
                    cc = c + rot @ lxy
                    parts, seats, d = _chair_parts(rng)
                    lay.add("chair", cc, yaw + cyaw, parts, seats)
                break
        # free-standing chairs
        for _ in range(int(rng.integers(0, 3)) + (1 if min_free_seats else 0)):
            parts, seats, d = _chair_parts(rng)
            for _t in range(20):
                c = rng.uniform(0.4, size - 0.4)
                yaw = float(rng.uniform(-np.pi, np.pi))
                fwd = np.array([np.cos(yaw), np.sin(yaw)])
                keep = (c + fwd * (d / 2 + 0.45), np.array([0.45, 0.35]), yaw)  # floor in front stays free
                if lay.fits(c, np.array([d, d]) / 2, yaw) and lay.fits(*keep, gap=0.0):
                    lay.add("chair", c, yaw, parts, seats, keepout=keep)
                    break
        room = Room(size=size, wall_height=float(rng.uniform(*wall_height_range)), boxes=lay.boxes, seats=lay.seats)
        for s in room.seats:
            fwd = np.array([np.cos(s.yaw), np.sin(s.yaw)])
            probe = s.position[:2] + fwd[None] * np.array([[0.55], [0.75], [0.95]])
            s.free_front = bool(np.all(room.is_free(probe, 0.25, exclude_items=(s.item,))))
        if len(room.seats) >= min_seats and sum(s.free_front for s in room.seats) >= min_free_seats:
            return room
    raise RuntimeError("generate_room: could not place the requested seats in 50 attempts")
