"""The scenario families (approach, conversation with turn-taking, side-by-side walking, sitting, hand-over) as
two ``Track``s in one room: the geometry that couples the wearer to the interactee and the room (distances and mutual
facing, seats, paths around furniture), then the upper body (gaze, gestures, nods, hand-over reach). ``play`` builds
one drawn scenario or raises ``Retry`` when it does not fit the room; ``Context`` carries the generator, the room and
the labels the scenario writes (segments, talker, hand-over)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seeme_ros.data import motion as mo
from seeme_ros.data.rooms import Room, Seat
from seeme_ros.data.synthetic.config import SCENARIOS, ScenarioWeights, SyntheticConfig
from seeme_ros.data.synthetic.tracks import Track, smoothstep, wrap_angle


@dataclass
class Segment:
    """A labelled frame range ``[start, stop)``; ``actor`` is "wearer", "interactee" or "both"."""

    label: str
    start: int
    stop: int
    actor: str = "both"


class Retry(Exception):
    """The drawn scenario does not fit this room; draw again (deterministically, from the same generator)."""


class Context:
    def __init__(self, rng: np.random.Generator, cfg: SyntheticConfig, room: Room, people: list[mo.Person]):
        self.rng, self.cfg, self.room, self.people = rng, cfg, room, people
        self.n, self.fps = cfg.num_frames, cfg.fps
        self.segments: list[Segment] = []
        self.phases: list[str] = []
        self.talk = np.zeros(self.n, np.int8)  # 0 nobody, 1 person a, 2 person b
        self.conversing = np.zeros(self.n, bool)
        self.handover = np.zeros(self.n, bool)
        self.look_ahead = np.zeros((self.n, 2), bool)  # per person: gaze on the way ahead instead of the other
        self.solvers: list[mo.SeatSolver | None] = [None, None]
        self.handover_roles: tuple | None = None
        self.arms_busy = np.zeros(self.n)  # 1 while a hand-over drives the arms (no gestures then)

    def frames(self, seconds: float) -> int:
        return int(round(seconds * self.fps))

    def seg(self, label: str, start: int, stop: int, actor: str = "both") -> None:
        if stop > start:
            self.segments.append(Segment(label, int(start), int(min(stop, self.n)), actor))


def _facing_pair(ctx: Context, d: float, clearance: float = 0.45, tries: int = 60):
    """Two free standing spots ``d`` apart with nothing between them: (a (2,), b (2,))."""
    rng, room = ctx.rng, ctx.room
    for _ in range(tries):
        a = room.sample_free(rng, clearance)
        if a is None:
            continue
        th = rng.uniform(-np.pi, np.pi)
        b = a + d * np.array([np.cos(th), np.sin(th)])
        between = a + np.linspace(0, 1, 7)[:, None] * (b - a)
        if room.is_free(b, clearance) and np.all(room.is_free(between, 0.2)):
            return a, b
    raise Retry("no free facing pair")


def _turns(ctx: Context, start: int, stop: int, first: int | None = None) -> None:
    """Turn-taking between person a (1) and b (2) over [start, stop)."""
    rng = ctx.rng
    who = int(rng.integers(1, 3)) if first is None else first
    t = start
    while t < stop:
        dur = ctx.frames(rng.uniform(1.5, 4.0))
        ctx.talk[t:min(t + dur, stop)] = who
        t += dur
        gap = ctx.frames(rng.uniform(0.0, 0.5))
        t += gap
        who = 3 - who
    ctx.conversing[start:stop] = True


def _converse(ctx: Context, a: Track, b: Track, start: int, stop: int, label: str = "conversation") -> None:
    a.stand(stop) if a.seat is None else a.seated(stop, a.seat, _solver(ctx, a.p))
    b.stand(stop) if b.seat is None else b.seated(stop, b.seat, _solver(ctx, b.p))
    _turns(ctx, start, stop)
    ctx.seg(label, start, stop)


def _solver(ctx: Context, p: mo.Person) -> mo.SeatSolver:
    k = ctx.people.index(p)
    if ctx.solvers[k] is None:
        ctx.solvers[k] = mo.SeatSolver(p)
    return ctx.solvers[k]


def _standing_spot_for_seat(track_person: mo.Person, seat: Seat, solver: mo.SeatSolver) -> tuple[np.ndarray, float]:
    """Root position and heading of a person standing in front of ``seat`` ready to sit down on it (the same feet
    position as when seated)."""
    h, k = solver.solve(seat.height)
    e_sit = mo.sit_angles(track_person, h, k, 1)
    e_stand = mo.gait_pose(track_person, np.zeros(1), np.zeros(1), np.zeros(1))
    j, _ = mo.fk_body(mo.euler_mats(np.concatenate([e_sit, e_stand])), track_person.height)
    sp = mo.support_points(j)[:, 2]
    r = mo.rotz2(seat.yaw)
    feet = seat.position[:2] + r @ sp[0]
    return feet - r @ sp[1], seat.yaw


def _track_on_seat(ctx: Context, p: mo.Person, seat: Seat) -> Track:
    tr = Track(p, ctx.n, ctx.fps, seat.position[:2], seat.yaw)
    tr.seat = tr.used_seat = seat
    tr.seat_angles = _solver(ctx, p).solve(seat.height)
    return tr


def _face(tr_pos, other_pos) -> float:
    d = np.asarray(other_pos) - np.asarray(tr_pos)
    return float(math.atan2(d[1], d[0]))


# ---- scenarios ----------------------------------------------------------------------------------------------------


def _sc_conversation(ctx: Context, handover: bool = False) -> tuple[Track, Track]:
    rng = ctx.rng
    dr = ctx.cfg.handover_distance if handover else ctx.cfg.conversation_distance
    a_xy, b_xy = _facing_pair(ctx, rng.uniform(*dr))
    ta = Track(ctx.people[0], ctx.n, ctx.fps, a_xy, _face(a_xy, b_xy) + rng.normal(0, 0.12))
    tb = Track(ctx.people[1], ctx.n, ctx.fps, b_xy, _face(b_xy, a_xy) + rng.normal(0, 0.12))
    if handover:
        _converse(ctx, ta, tb, 0, ctx.n, "conversation")
        planned = _plan_handover(ctx, ta, tb, min(ctx.frames(rng.uniform(0.8, 5.0)), ctx.n - ctx.frames(3.0)))
        ctx.phases.append("handover" if planned else "conversation")
    else:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, 0, ctx.n)
    return ta, tb


def _path_prefix(path: np.ndarray, length: float) -> np.ndarray:
    """The first ``length`` metres of a polyline (K, 2)."""
    seglen = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    length = float(np.clip(length, 1e-3, cum[-1]))
    k = min(int(np.searchsorted(cum, length, side="right")) - 1, len(seglen) - 1)
    end = path[k] + (path[k + 1] - path[k]) * (length - cum[k]) / max(seglen[k], 1e-9)
    return np.concatenate([path[: k + 1], end[None]])


def _approach_paths(ctx: Context, d: float, both: bool) -> tuple[np.ndarray, np.ndarray, bool]:
    """Paths of an approach: a collision-free path between two free spots, walked by a alone (stopping ``d`` short
    of b) or by both (meeting ``d`` apart, each covering a share proportional to its speed). Returns (a's path, b's
    path (a single point when b stands), whether the path goes around furniture); prefers detours half of the time."""
    rng, room = ctx.rng, ctx.room
    want_detour = rng.random() < 0.5
    best = None
    for _ in range(30):
        a, b = room.sample_free(rng, 0.45), room.sample_free(rng, 0.45)
        if a is None or b is None:
            continue
        path = room.plan_path(a, b, 0.4)
        if path is None:
            continue
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        if not d + (2.5 if both else 1.8) <= length <= d + 7.0:
            continue
        detour = len(path) > 2
        if best is None or detour == want_detour:
            best = (path, length, detour)
        if detour == want_detour:
            break
    if best is None:
        raise Retry("no approach path")
    path, length, detour = best
    if both:
        va, vb = ctx.people[0].speed, ctx.people[1].speed
        share = (length - d) * va / (va + vb)
        a_path, b_path = _path_prefix(path, share), _path_prefix(path[::-1], length - d - share)
    else:
        a_path, b_path = _path_prefix(path, length - d), path[-1:]
    gap = float(np.linalg.norm(a_path[-1] - b_path[-1]))
    if gap < 0.8 or gap > 1.8:
        raise Retry("approach ends too close or too far")
    return a_path, b_path, detour


def _sc_approach(ctx: Context) -> tuple[Track, Track]:
    rng, cfg = ctx.rng, ctx.cfg
    then_handover = rng.random() < cfg.two_phase_prob * 0.6
    d = rng.uniform(*(cfg.handover_distance if then_handover else cfg.conversation_distance))
    both = rng.random() < 0.4
    a_path, b_path, detour = _approach_paths(ctx, max(d, 0.85), both)
    a_fin, b_fin = a_path[-1], b_path[-1]
    ta = Track(ctx.people[0], ctx.n, ctx.fps, a_path[0], _face(a_path[0], a_path[1]) + rng.normal(0, 0.4))
    s0 = ctx.frames(rng.uniform(0.0, 1.0))
    ta.stand(s0)
    if both:
        tb = Track(ctx.people[1], ctx.n, ctx.fps, b_path[0], _face(b_path[0], b_path[1]) + rng.normal(0, 0.4))
        tb.stand(s0)
        e1 = ta.walk(a_path, face=b_fin)
        e2 = tb.walk(b_path, face=a_fin)
        arrive = max(e1, e2)
        ctx.seg("walk", s0, e1, "a")
        ctx.seg("walk", s0, e2, "b")
    else:
        tb = Track(ctx.people[1], ctx.n, ctx.fps, b_fin, _face(b_fin, a_path[0]) + rng.normal(0, 0.6))
        arrive = ta.walk(a_path, face=b_fin)
        ctx.seg("walk", s0, arrive, "a")
        # b turns towards the approaching person when they are about 1.5 s away
        t_turn = max(int(arrive - 1.5 * ctx.fps), s0)
        tb.stand(t_turn)
        tb.turn(_face(b_fin, a_fin))
        arrive = max(arrive, tb.t)
    ctx.look_ahead[: arrive, 0] = ta.walking[:arrive]
    ctx.look_ahead[: arrive, 1] = tb.walking[:arrive]
    label = "approach_around" if detour else "approach"
    ctx.phases.append(label)
    ctx.seg(label, 0, arrive)
    if arrive >= ctx.n - ctx.frames(1.0):
        ta.stand(ctx.n)
        tb.stand(ctx.n)
        return ta, tb
    # both stand still facing each other (a final small turn if the heading drifted)
    for tr, other in ((ta, tb), (tb, ta)):
        tr.stand(arrive)
        tr.turn(_face(tr.pos, other.pos))
    _check_distance(ta, tb, cfg.handover_distance if then_handover else cfg.conversation_distance)
    start = max(ta.t, tb.t)
    if then_handover:
        _converse(ctx, ta, tb, start, ctx.n)
        ho = min(start + ctx.frames(rng.uniform(0.3, 1.5)), ctx.n - ctx.frames(3.0))
        planned = ho > start and _plan_handover(ctx, ta, tb, ho)
        ctx.phases.append("handover" if planned else "conversation")
    else:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, start, ctx.n)
    return ta, tb


def _check_distance(ta: Track, tb: Track, drawn: tuple[float, float], slack: float = 0.1) -> None:
    """Turning in place pivots on the feet and shifts the pelvis a little: reject the rare layouts where the
    distance left the drawn range by more than ``slack``."""
    d = float(np.linalg.norm(ta.pos - tb.pos))
    if not drawn[0] - slack <= d <= drawn[1] + slack:
        raise Retry(f"distance {d:.2f} m after turning")


def _offset_path(path: np.ndarray, off: float) -> np.ndarray:
    seg = np.diff(path, axis=0)
    nrm = np.stack([-seg[:, 1], seg[:, 0]], 1) / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    vn = np.concatenate([nrm[:1], nrm[:-1] + nrm[1:], nrm[-1:]])
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-9)
    cosh = np.concatenate([[1.0], (nrm[:-1] * nrm[1:]).sum(1) * 0.5 + 0.5, [1.0]])
    scale = 1.0 / np.sqrt(np.maximum(cosh, 0.25))  # miter, limited to 2x
    return path + off * vn * scale[:, None]


def _sc_side_by_side(ctx: Context) -> tuple[Track, Track]:
    rng, cfg, room = ctx.rng, ctx.cfg, ctx.room
    d = rng.uniform(*cfg.side_by_side_distance)
    clear = 0.3 + d / 2
    v = float(np.clip(0.5 * (ctx.people[0].speed + ctx.people[1].speed), 0.6, 1.4))
    stop_early = rng.random() < cfg.two_phase_prob
    walk_s = rng.uniform(4.0, 6.5) if stop_early else cfg.episode_seconds + 1.0
    need = v * walk_s
    start = room.sample_free(rng, clear)
    if start is None:
        raise Retry("no room to walk side by side")
    pts = [start]
    length = 0.0
    for _ in range(25):
        if length >= need:
            break
        nxt = room.sample_free(rng, clear)
        if nxt is None or np.linalg.norm(nxt - pts[-1]) < 1.5:
            continue
        leg = room.plan_path(pts[-1], nxt, clear)
        if leg is None:
            continue
        if len(pts) > 1:  # no sharp U-turns
            d0 = pts[-1] - pts[-2]
            d1 = leg[1] - leg[0]
            if (d0 @ d1) / (np.linalg.norm(d0) * np.linalg.norm(d1) + 1e-9) < -0.3:
                continue
        pts.extend(list(leg[1:]))
        length += float(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum())
    if length < min(need, 2.5):
        raise Retry("side-by-side path too short")
    center = np.array(pts)
    # trim the centre path to the walking length
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(center, axis=0), axis=1))])
    if cum[-1] > need:
        k = int(np.searchsorted(cum, need))
        end = center[k - 1] + (center[k] - center[k - 1]) * (need - cum[k - 1]) / (cum[k] - cum[k - 1])
        center = np.concatenate([center[:k], end[None]])
        cum = np.concatenate([cum[:k], [need]])
    left_is_a = rng.random() < 0.5
    paths = [_offset_path(center, d / 2 if left_is_a else -d / 2), _offset_path(center, -d / 2 if left_is_a else d / 2)]
    for pth in paths:
        dense = np.concatenate([pth[i] + np.linspace(0, 1, 8)[:, None] * (pth[i + 1] - pth[i])
                                for i in range(len(pth) - 1)])
        if not np.all(room.is_free(dense, 0.25)):
            raise Retry("side-by-side offset path hits furniture")
    psi0 = _face(center[0], center[1])
    ta = Track(ctx.people[0], ctx.n, ctx.fps, paths[0][0], psi0)
    tb = Track(ctx.people[1], ctx.n, ctx.fps, paths[1][0], psi0)
    in_step = rng.random() < 0.4
    if in_step:  # same stride length, hence the same cadence at the same speed
        tb.p.stride *= ta.table(v).stride / tb.table(v).stride
        tb._tables.clear()
    s0 = ctx.frames(rng.uniform(0.0, 0.6))
    t = (np.arange(ctx.n) - s0) / ctx.fps
    s_center = v * np.maximum(t - 0.3, 0.0)
    ends = []
    for tr, pth in ((ta, paths[0]), (tb, paths[1])):
        pcum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pth, axis=0), axis=1))])
        carrot = np.interp(s_center, cum, pcum)
        tr.stand(s0)
        phase = 0.0 if (tr is ta or in_step) else float(rng.uniform(0.2, 0.8))
        ends.append(tr.walk(pth, speed=v, carrot=carrot, phase=phase))
    ctx.look_ahead[:, 0] = ta.walking
    ctx.look_ahead[:, 1] = tb.walking
    stop = max(ends)
    ctx.phases.append("side_by_side")
    ctx.seg("side_by_side", s0, stop)
    _turns(ctx, s0, stop)
    ctx.conversing[s0:stop] = False  # talking while walking: gaze mostly ahead
    if stop < ctx.n - ctx.frames(1.5):
        for tr, other in ((ta, tb), (tb, ta)):
            tr.stand(stop)
            tr.turn(_face(tr.pos, other.pos))
        _check_distance(ta, tb, cfg.side_by_side_distance)
        start = max(ta.t, tb.t)
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, start, ctx.n)
    else:
        ta.stand(ctx.n)
        tb.stand(ctx.n)
    return ta, tb


def _seat_pairs(room: Room) -> list[tuple[Seat, Seat]]:
    out = []
    for i, s in enumerate(room.seats):
        for t in room.seats[i + 1:]:
            d = t.position[:2] - s.position[:2]
            dist = float(np.linalg.norm(d))
            if not 0.5 <= dist <= 2.6:
                continue
            ang_s = abs(wrap_angle(math.atan2(d[1], d[0]) - s.yaw))
            ang_t = abs(wrap_angle(math.atan2(-d[1], -d[0]) - t.yaw))
            if ang_s < math.radians(100) and ang_t < math.radians(100):
                out.append((s, t))
    return out


def _stand_near_seat(ctx: Context, seat: Seat, anchor: np.ndarray | None = None) -> np.ndarray:
    """A free standing spot in front of ``seat`` (1.0-1.6 m from it), or, with ``anchor`` (where the seat's user
    stands before sitting down / after standing up), at a conversational distance in front of the anchor."""
    rng, room = ctx.rng, ctx.room
    base = seat.position[:2] if anchor is None else anchor
    for _ in range(40):
        if anchor is None:
            ang, dist = seat.yaw + rng.uniform(-0.9, 0.9), rng.uniform(1.0, 1.6)
        else:
            ang, dist = seat.yaw + rng.uniform(-0.5, 0.5), rng.uniform(*ctx.cfg.conversation_distance)
        xy = base + dist * np.array([np.cos(ang), np.sin(ang)])
        between = base + np.linspace(0.3, 1.0, 5)[:, None] * (xy - base)
        if room.is_free(xy, 0.4) and np.all(room.is_free(between[1:], 0.2, exclude_items=(seat.item,))):
            return xy
    raise Retry("no standing spot near the seat")


def _sc_sitting(ctx: Context) -> tuple[Track, Track]:
    rng, room = ctx.rng, ctx.room
    pairs = _seat_pairs(room)
    free = [s for s in room.seats if s.free_front]
    variant = rng.choice(["both", "one", "sit_down", "stand_up"], p=[0.3, 0.2, 0.25, 0.25])
    if variant == "both" and not pairs:
        variant = "one"
    if variant in ("sit_down", "stand_up") and not free:
        variant = "one"
    if not room.seats:
        raise Retry("no seats")
    pa, pb = ctx.people
    if variant == "both":
        s1, s2 = pairs[int(rng.integers(len(pairs)))]
        ta, tb = _track_on_seat(ctx, pa, s1), _track_on_seat(ctx, pb, s2)
        ctx.phases.append("sitting")
        _converse(ctx, ta, tb, 0, ctx.n, "sitting")
        return ta, tb
    seat = free[int(rng.integers(len(free)))] if variant in ("sit_down", "stand_up") else \
        room.seats[int(rng.integers(len(room.seats)))]
    # the other person: seated on a paired seat or standing in front
    other_seat = None
    if variant != "one" and rng.random() < 0.4:
        partners = [t if s is seat else s for s, t in pairs if seat in (s, t)]
        other_seat = partners[int(rng.integers(len(partners)))] if partners else None
    solver = _solver(ctx, pa)
    stand_xy = _standing_spot_for_seat(pa, seat, solver)[0] if variant != "one" else None
    if other_seat is not None:
        tb = _track_on_seat(ctx, pb, other_seat)
    else:
        xy = _stand_near_seat(ctx, seat, stand_xy)
        look = seat.position[:2] if stand_xy is None else stand_xy
        tb = Track(pb, ctx.n, ctx.fps, xy, _face(xy, look) + rng.normal(0, 0.1))
    if variant == "one":
        ta = _track_on_seat(ctx, pa, seat)
        ctx.phases.append("sitting")
        _converse(ctx, ta, tb, 0, ctx.n, "sitting")
        return ta, tb
    if variant == "sit_down":
        xy, yaw = _standing_spot_for_seat(pa, seat, solver)
        ta = Track(pa, ctx.n, ctx.fps, xy, yaw)
        ta.seat_angles = solver.solve(seat.height)
        t_s = ctx.frames(rng.uniform(1.0, 5.0))
        _converse(ctx, ta, tb, 0, t_s, "conversation")
        ta.seat = None
        ta.seat_angles = solver.solve(seat.height)
        t_e = ta.sit_transition(rng.uniform(1.2, 1.8), down=True)
        ta.seat = ta.used_seat = seat
        tb.stand(t_e) if tb.seat is None else tb.seated(t_e, tb.seat, _solver(ctx, pb))
        ctx.phases.extend(["conversation", "sit_down"])
        ctx.seg("sit_down", t_s, t_e, "a")
        _converse(ctx, ta, tb, t_e, ctx.n, "sitting")
        return ta, tb
    # stand up, then keep talking or walk up to the other person
    ta = _track_on_seat(ctx, pa, seat)
    t_s = ctx.frames(rng.uniform(1.0, 4.0))
    _converse(ctx, ta, tb, 0, t_s, "sitting")
    ta.seat = None
    t_e = ta.sit_transition(rng.uniform(1.2, 1.8), down=False)
    ctx.seg("stand_up", t_s, t_e, "a")
    ctx.phases.append("stand_up")
    walk_to = None
    if tb.seat is None and rng.random() < 0.6:
        goal = tb.xy0 + np.array([np.cos(tb.psi[0]), np.sin(tb.psi[0])]) * rng.uniform(*ctx.cfg.conversation_distance)
        if room.is_free(goal, 0.4) and np.linalg.norm(goal - ta.pos) > 0.8:
            walk_to = room.plan_path(ta.pos, goal, 0.35)
    tb.stand(t_e) if tb.seat is None else tb.seated(t_e, tb.seat, _solver(ctx, pb))
    if walk_to is not None:
        e = ta.walk(walk_to, face=tb.xy0)
        ctx.look_ahead[t_e:e, 0] = ta.walking[t_e:e]
        ctx.seg("walk", t_e, e, "a")
        ctx.phases.append("approach")
        if e < ctx.n:
            ta.stand(e)
            ta.turn(_face(ta.pos, tb.pos))
            tb.stand(ta.t)
        t_e = max(ta.t, e)
    elif tb.seat is None and t_e < ctx.n:  # stood up facing away from the seat: turn to the other person
        ta.turn(_face(ta.pos, tb.pos))
        tb.stand(ta.t)
        t_e = ta.t
    if t_e < ctx.n:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, t_e, ctx.n)
    return ta, tb


def _plan_handover(ctx: Context, ta: Track, tb: Track, t0: int) -> bool:
    """Schedule a hand-over starting at frame ``t0`` (both standing still, facing): the giver extends a hand, the
    receiver reaches so that its wrist meets the giver's hand, they hold, then both retract. False when it does not
    fit in the episode."""
    rng = ctx.rng
    giver, recv = (ta, tb) if rng.random() < 0.5 else (tb, ta)
    reach = ctx.frames(rng.uniform(0.7, 1.0))
    hold = ctx.frames(rng.uniform(0.5, 0.9))
    back = ctx.frames(rng.uniform(0.6, 0.9))
    lag = ctx.frames(rng.uniform(0.15, 0.35))
    if t0 < 0 or t0 + reach + lag + hold + back >= ctx.n:
        return False
    n = ctx.n
    t = np.arange(n)
    m_g = np.clip((t - t0) / reach, 0, 1) - np.clip((t - (t0 + reach + lag + hold)) / back, 0, 1)
    m_r = np.clip((t - t0 - lag) / reach, 0, 1) - np.clip((t - (t0 + reach + lag + hold)) / back, 0, 1)
    m_g, m_r = smoothstep(m_g), smoothstep(m_r)
    hold_sl = slice(t0 + reach + lag, t0 + reach + lag + hold)
    # lean towards the other person while reaching
    for tr, m in ((giver, m_g), (recv, m_r)):
        tr.upper[:, mo.J["spine1"], 0] += 0.12 * m
        tr.upper[:, mo.J["spine2"], 0] += 0.08 * m
    g_side = "right" if giver.p.right_handed else "left"
    r_side = "right" if recv.p.right_handed else "left"
    jg, rg = giver.room_fk()
    jr, rr = recv.room_fk()
    sg = jg[hold_sl, mo.J[g_side + "_shoulder"]].mean(0)
    sr = jr[hold_sl, mo.J[r_side + "_shoulder"]].mean(0)
    lg, lr = giver.p.arm_length, recv.p.arm_length
    span = float(np.linalg.norm((sr - sg)[:2]))
    if span > 0.86 * (lg + lr):
        raise Retry("hand-over out of reach")
    alpha = lg / (lg + lr)
    meet = sg + alpha * (sr - sg)
    drop = min(np.sqrt(max((0.86 * lg) ** 2 - (alpha * span) ** 2, 0.0)),
               np.sqrt(max((0.86 * lr) ** 2 - ((1 - alpha) * span) ** 2, 0.0)))
    meet[2] -= 0.8 * drop
    # giver's wrist: from its own path to the meeting point
    wg = jg[:, mo.J[g_side + "_wrist"]]
    target_g = wg + m_g[:, None] * (meet - wg)
    sh, el, _ = mo.arm_ik(jg, rg, target_g, g_side, giver.p.height, _pole(giver, g_side))
    giver.ik.append((g_side, sh, el, np.clip(m_g * 3, 0, 1)))
    hand = giver.room_fk()[0][:, mo.J[g_side + "_hand"]]
    wr = jr[:, mo.J[r_side + "_wrist"]]
    target_r = wr + m_r[:, None] * (hand - wr)
    sh, el, _ = mo.arm_ik(jr, rr, target_r, r_side, recv.p.height, _pole(recv, r_side))
    recv.ik.append((r_side, sh, el, np.clip(m_r * 3, 0, 1)))
    ctx.handover[hold_sl] = True
    ctx.arms_busy = np.maximum(ctx.arms_busy, ((m_g > 0) | (m_r > 0)).astype(float))
    ctx.handover_roles = (giver, recv, g_side, r_side)
    ctx.seg("handover", t0, t0 + reach + lag + hold + back, "a" if giver is ta else "b")
    return True


def _pole(tr: Track, side: str) -> np.ndarray:
    out = 1.0 if side == "left" else -1.0
    left = np.stack([-np.sin(tr.psi), np.cos(tr.psi), np.zeros(tr.n)], 1)
    fwd = np.stack([np.cos(tr.psi), np.sin(tr.psi), np.zeros(tr.n)], 1)
    return np.array([0.0, 0.0, -1.0]) + 0.6 * out * left - 0.3 * fwd


# ---- upper body: gaze, gestures, nods -----------------------------------------------------------------------------


def _upper_body(ctx: Context, tracks: tuple[Track, Track]) -> None:
    rng, n, fps = ctx.rng, ctx.n, ctx.fps
    heads = [tr.head_room() for tr in tracks]
    for i, tr in enumerate(tracks):
        other = heads[1 - i]
        me = heads[i]
        fwd = np.stack([np.cos(tr.psi), np.sin(tr.psi), np.zeros(n)], 1)
        ahead = me + 2.0 * fwd - np.array([0.0, 0.0, 0.6])
        to_other = other - me
        ang = np.abs(wrap_angle(np.arctan2(to_other[:, 1], to_other[:, 0]) - tr.psi))
        dist = np.linalg.norm(to_other[:, :2], axis=1)
        talking = ctx.talk == (i + 1)
        listening = ctx.talk == (2 - i)
        look_other = ~ctx.look_ahead[:, i] | ((ang < 1.0) & (dist < 5.0))
        # walking side by side and talking: look at the partner now and then
        chat = ctx.look_ahead[:, i] & (ctx.talk > 0)
        glance_partner = np.zeros(n, bool)
        t = 0
        while t < n:
            t += int(rng.uniform(0.8, 2.5) * fps)
            glance_partner[t:t + int(rng.uniform(0.5, 1.2) * fps)] = True
        look_other = look_other | (chat & glance_partner & (ang < 1.6))
        target = np.where(look_other[:, None], other, ahead)
        # glances away during conversations
        t = int(rng.uniform(0.5, 3.0) * fps)
        while t < n:
            dur = int(rng.uniform(0.4, 1.2) * fps)
            away = np.array([rng.normal(0, 1.0), rng.normal(0, 1.0), rng.uniform(-0.8, 0.3)])
            if not ctx.look_ahead[t, i]:
                target[t:t + dur] = target[t:t + dur] + away
            t += dur + int(rng.uniform(1.5, 5.0) * fps)
        yaw, pitch = mo.gaze_angles(me, tr.psi, target)
        yaw, pitch = mo.smooth(yaw, 3.0), mo.smooth(pitch, 3.0)
        mo.apply_gaze(tr.upper, yaw, pitch)
        # gestures (talker) and still arms / nods (listener)
        moving = tr.walking.astype(float)
        sitting = tr.sit > 0.5
        busy = np.clip(mo.smooth(ctx.arms_busy, 6.0) * 2.0 + ctx.arms_busy, 0.0, 1.0)
        g = mo.smooth(talking.astype(float), 6.0) * (1.0 - 0.6 * moving) * (1.0 - 0.3 * sitting)
        g = g * (1.0 - busy)
        tr.upper += mo.gesture_pose(tr.p, rng, n, fps, g)
        lw = mo.smooth((listening & ~tr.walking & ~sitting).astype(float), 6.0)
        tr.upper += mo.listen_pose(tr.p, lw)
        tr.upper[:, mo.HEAD, 0] += mo.nod_signal(rng, listening & ctx.conversing, fps, tr.p.nod_amp)


def draw_scenario(rng: np.random.Generator, w: ScenarioWeights) -> str:
    p = np.array([getattr(w, s) for s in SCENARIOS], np.float64)
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"scenario weights must be >= 0 with a positive sum, got {w}")
    return SCENARIOS[int(rng.choice(len(SCENARIOS), p=p / p.sum()))]


def play(ctx: Context, scenario: str) -> tuple[Track, Track]:
    """Both tracks of ``scenario`` over the whole episode, upper body included; ``Retry`` when it does not fit."""
    if scenario == "approach":
        tracks = _sc_approach(ctx)
    elif scenario == "conversation":
        tracks = _sc_conversation(ctx)
    elif scenario == "handover":
        tracks = _sc_conversation(ctx, handover=True)
    elif scenario == "side_by_side":
        tracks = _sc_side_by_side(ctx)
    else:
        tracks = _sc_sitting(ctx)
    for tr in tracks:
        if tr.t < ctx.n:
            tr.stand(ctx.n) if tr.sit[tr.t - 1] < 0.5 else tr.seated(ctx.n, tr.seat, _solver(ctx, tr.p))
    _upper_body(ctx, tracks)
    return tracks
