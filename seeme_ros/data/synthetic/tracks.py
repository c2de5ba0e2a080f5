"""One person's motion over an episode (``Track``): activities in time order (stand, walk along a path, turn, sit
down on / stand up from a seat, seated) filling the leg parameters frame by frame, foot-pinned root integration, and
the room-frame SMPL sequence; plus the small angle helpers the scenarios share."""

from __future__ import annotations

import math

import numpy as np

from seeme_ros.body import rotations as rot
from seeme_ros.body.params import SmplSequence
from seeme_ros.data import motion as mo
from seeme_ros.data.rooms import Seat


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def smoothstep(u):
    """Quintic ease 0 -> 1 on u in [0, 1] (clipped), zero velocity and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)


class Track:
    """One person's motion over the episode in the room frame, built activity by activity in time order.

    Each activity fills its frames' leg parameters (gait phase and amplitudes, sitting blend, heading, support) and
    commits them: FK in the body frame and the foot-pinned root integration continuing from the previous frame.
    """

    def __init__(self, person: mo.Person, n: int, fps: float, xy, psi: float):
        self.p = person
        self.n, self.fps = n, fps
        self.phi = np.zeros(n)
        self.a_s = np.zeros(n)
        self.a_l = np.zeros(n)
        self.sit = np.zeros(n)
        self.lean = np.zeros(n)  # extra trunk lean of sit transitions (pelvis + spine)
        self.psi = np.full(n, float(psi))
        self.support = np.full(n, mo.SUPPORT_BOTH)
        self.walking = np.zeros(n, bool)
        self.seat_angles = (1.5, 1.5)
        self.seat: Seat | None = None  # the seat the person is on now
        self.used_seat: Seat | None = None  # the seat the person sat on during the episode
        self.xy0 = np.asarray(xy, np.float64)
        self.root_xy = np.zeros((n, 2))
        self.joints_b = np.zeros((n, mo.NJ, 3))
        self.rots_b = np.zeros((n, mo.NJ, 3, 3))
        self.sup = np.zeros((n, 3, 2))
        self.t = 0
        self._tables: dict[float, mo.GaitTable] = {}
        self.upper = np.zeros((n, mo.NJ, 3))  # upper-body angle offsets added at the end
        self.ik: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []  # (side, shoulder, elbow, weight)

    # state
    def table(self, speed: float) -> mo.GaitTable:
        """Gait table at the stride amplitude of ``speed`` (cached)."""
        scale = round(self.p.stride_scale(speed), 3)
        if scale not in self._tables:
            self._tables[scale] = mo.GaitTable(self.p, scale)
        return self._tables[scale]

    @property
    def pos(self) -> np.ndarray:
        return self.root_xy[self.t - 1] if self.t > 0 else self.xy0

    @property
    def heading(self) -> float:
        return float(self.psi[self.t - 1]) if self.t > 0 else float(self.psi[0])

    def leg_angles(self, sl: slice) -> np.ndarray:
        e = mo.gait_pose(self.p, self.phi[sl], self.a_s[sl], self.a_l[sl])
        w = smoothstep(self.sit[sl])
        if np.any(w > 0):
            es = mo.sit_angles(self.p, *self.seat_angles, len(w))
            e = (1 - w)[:, None, None] * e + w[:, None, None] * es
        lean = self.lean[sl]
        e[:, 0, 0] += 0.6 * lean
        e[:, mo.J["left_hip"], 0] -= 0.6 * lean
        e[:, mo.J["right_hip"], 0] -= 0.6 * lean
        e[:, mo.J["spine1"], 0] += 0.25 * lean
        e[:, mo.J["spine2"], 0] += 0.15 * lean
        e[:, mo.J["neck"], 0] -= 0.3 * lean
        return e

    def commit(self, t1: int) -> None:
        t0, t1 = self.t, min(t1, self.n)
        if t1 <= t0:
            return
        sl = slice(t0, t1)
        joints, rots = mo.fk_body(mo.euler_mats(self.leg_angles(sl)), self.p.height)
        self.joints_b[sl], self.rots_b[sl] = joints, rots
        self.sup[sl] = mo.support_points(joints)
        start = int(self.support[t0 - 1]) if t0 > 0 else mo.SUPPORT_BOTH
        self.support[sl] = mo.resolve_support(mo.sole_heights(joints, self.p.height), self.phi[sl], self.support[sl],
                                              start)
        prev = (self.sup[t0 - 1], float(self.psi[t0 - 1])) if t0 > 0 else None
        self.root_xy[sl] = mo.integrate_root(self.sup[sl], self.psi[sl], self.support[sl], self.pos, prev)
        self.t = t1

    def _hold(self, t1: int) -> None:
        sl = slice(self.t, min(t1, self.n))
        if self.t > 0:
            self.phi[sl] = self.phi[self.t - 1]
            self.sit[sl] = self.sit[self.t - 1]
            self.psi[sl] = self.psi[self.t - 1]
        self.support[sl] = mo.SUPPORT_BOTH

    # activities
    def stand(self, t1: int) -> None:
        self._hold(t1)
        self.sit[self.t:t1] = 0.0
        self.commit(t1)

    def seated(self, t1: int, seat: Seat, solver: mo.SeatSolver) -> None:
        self.seat = self.used_seat = seat
        self.seat_angles = solver.solve(seat.height)
        self._hold(t1)
        self.sit[self.t:t1] = 1.0
        self.commit(t1)

    def sit_transition(self, seconds: float, down: bool) -> int:
        t0 = self.t
        k = max(int(seconds * self.fps), 2)
        t1 = min(t0 + k, self.n)
        self._hold(t1)
        u = (np.arange(t0, t1) - t0 + 1) / k
        self.sit[t0:t1] = u if down else 1 - u
        self.lean[t0:t1] = 0.55 * np.sin(np.pi * u)
        self.commit(t1)
        return t1

    def turn(self, target_psi: float, rate: float = 1.6) -> int:
        """Step in place while turning to ``target_psi`` (pivoting on the stance foot, no skating)."""
        start = self.heading
        delta = float(wrap_angle(target_psi - start))
        if abs(delta) < math.radians(8):
            return self.t
        t0 = self.t
        k = int(max(0.9, abs(delta) / rate + 0.4) * self.fps)
        t1 = min(t0 + k, self.n)
        u = (np.arange(t0, t1) - t0 + 1) / k
        phi0 = self.phi[t0 - 1] if t0 > 0 else 0.0
        phi0 = math.floor(phi0) + (1.0 if phi0 % 1 > 0 else 0.0)  # start at a left heel strike
        self.phi[t0:t1] = phi0 + np.arange(1, t1 - t0 + 1) * 1.2 / self.fps
        env = np.sin(np.pi * u) ** 0.5
        self.a_l[t0:t1] = 0.45 * env
        self.a_s[t0:t1] = 0.0
        self.psi[t0:t1] = start + delta * smoothstep((u - 0.1) / 0.8)
        self.support[t0:t1] = np.where(self.a_l[t0:t1] > 0.02, mo.SUPPORT_AUTO, mo.SUPPORT_BOTH)
        self.sit[t0:t1] = 0.0
        self.commit(t1)
        return t1

    def walk(self, path: np.ndarray, t_max: int | None = None, speed: float | None = None,
             face: np.ndarray | None = None, carrot: np.ndarray | None = None, stop: bool = True,
             phase: float = 0.0) -> int:
        """Walk along ``path`` (K, 2) from the current position; returns the frame after the stop.

        The heading pursues a point 0.7 m ahead on the path (``face`` instead during the last 0.3 m), the cadence
        follows ``carrot`` (per-frame target arc length on the path) when given, and the amplitude ramps down so that
        the walk stops at the path's end. ``phase``: gait phase of the first step (0 = left foot first).
        """
        n, fps = self.n, self.fps
        dt = 1.0 / fps
        t_max = n if t_max is None else min(t_max, n)
        v = self.p.speed if speed is None else speed
        tab = self.table(v)
        f = v / tab.stride
        seg = np.diff(path, axis=0)
        seglen = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
        cum = np.concatenate([[0.0], np.cumsum(seglen)])
        total = float(cum[-1])
        x = np.array(self.pos, np.float64)
        psi = self.heading
        phi = float(self.phi[self.t - 1]) if self.t > 0 else 0.0
        phi = math.floor(phi) + (1.0 if phi % 1 > 0 else 0.0) + phase
        amp = 0.0
        ramp_cycles = 0.6  # amplitude ramps over 0.6 gait cycle
        ramp = f / ramp_cycles
        stop_dist = tab.stop_distance(ramp_cycles)
        stopping = False
        s_prev = 0.0
        old, sole = tab.lookup(phi, amp)
        psi_old = psi
        sup = int(self.support[self.t - 1]) if self.t > 0 else mo.SUPPORT_BOTH
        t = self.t
        end = t_max
        while t < t_max:
            ab = x[None] - path[:-1]
            u = np.clip((ab * seg).sum(1) / seglen**2, 0.0, 1.0)
            d = np.linalg.norm(ab - u[:, None] * seg, axis=1)
            s_all = cum[:-1] + u * seglen
            d = np.where(s_all >= s_prev - 0.5, d, np.inf)
            k = int(np.argmin(d))
            s_proj = float(s_all[k])
            s_prev = max(s_prev, s_proj)
            rem = total - s_proj
            if stop and rem < 1.0:
                # near the end: signed distance along the last segment (negative: overshoot) when on the line,
                # else the straight distance (the pursuit is still closing in)
                to_end = path[-1] - x
                along = float(to_end @ seg[-1]) / seglen[-1]
                lateral = abs(float(to_end[0] * seg[-1][1] - to_end[1] * seg[-1][0])) / seglen[-1]
                rem = along if lateral < 0.12 or along < 0.5 else float(np.hypot(*to_end))
            if stop and (stopping or rem < stop_dist):
                # closed-loop stop: the distance still walked scales with amp^2
                stopping = True
                target = math.sqrt(max(rem, 0.0) / stop_dist)
                amp = max(min(amp, target), amp - 2.5 * ramp * dt)
                if amp < 0.04:
                    amp = 0.0
                if amp == 0.0:
                    end = t
                    break
            else:
                amp = min(1.0, amp + ramp * dt)
            rate = f
            if carrot is not None:
                rate *= float(np.clip(1.0 + 0.6 * (carrot[t] - s_proj), 0.6, 1.4))
            phi += rate * dt
            ahead = min(s_proj + 0.7, total)
            kk = min(int(np.searchsorted(cum, ahead, side="right")) - 1, len(seg) - 1)
            look = path[kk] + seg[kk] * (ahead - cum[kk]) / seglen[kk]
            if face is not None and rem < 0.3:
                look = face
            dl = look - x
            if np.hypot(*dl) > 0.1:
                err = float(wrap_angle(math.atan2(dl[1], dl[0]) - psi))
                psi += float(np.clip(4.5 * err * dt, -2.5 * dt, 2.5 * dt))
            new, sole = tab.lookup(phi, amp)
            sup = mo.SUPPORT_BOTH if amp <= 0.02 else mo.choose_support(sup, sole[0], sole[1], phi)
            c, s = math.cos(psi), math.sin(psi)
            co, so = math.cos(psi_old), math.sin(psi_old)
            pn, po = new[sup], old[sup]
            x = x - np.array([c * pn[0] - s * pn[1] - (co * po[0] - so * po[1]),
                              s * pn[0] + c * pn[1] - (so * po[0] + co * po[1])])
            self.phi[t], self.a_s[t], self.a_l[t], self.psi[t] = phi, amp * tab.scale, amp, psi
            self.support[t] = mo.SUPPORT_AUTO if sup != mo.SUPPORT_BOTH else mo.SUPPORT_BOTH
            self.walking[t] = amp > 0.0
            self.sit[t] = 0.0
            old, psi_old = new, psi
            t += 1
        self.commit(end)
        return end

    # results
    def root_z(self) -> np.ndarray:
        return -mo.lowest_sole(self.joints_b, self.p.height)

    def head_room(self) -> np.ndarray:
        """Approximate head positions (T, 3) in the room frame (before gaze and gestures)."""
        rz = mo.rotz2(self.psi)
        xy = self.root_xy + np.einsum("tij,tj->ti", rz, self.joints_b[:, mo.HEAD, :2])
        return np.concatenate([xy, (self.root_z() + self.joints_b[:, mo.HEAD, 2])[:, None]], axis=1)

    def full_angles(self) -> np.ndarray:
        return self.leg_angles(slice(0, self.n)) + self.upper

    def local_mats(self) -> np.ndarray:
        mats = mo.euler_mats(self.full_angles())
        for side, shoulder, elbow, w in self.ik:
            for j, r in ((mo.J[side + "_shoulder"], shoulder), (mo.J[side + "_elbow"], elbow)):
                on = w > 0
                mats[on, j] = mo.slerp_mats(mats[on, j], r[on], w[on])
        return mats

    def room_fk(self, mats: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Joints (T, 24, 3) and global rotations in the room frame for the current pose."""
        mats = self.local_mats() if mats is None else mats
        joints, rots = mo.fk_body(mats, self.p.height)
        r3 = rot.yaw_matrix(self.psi)
        root = np.concatenate([self.root_xy, self.root_z()[:, None]], axis=1)
        return joints @ np.swapaxes(r3, -1, -2) + root[:, None], r3[:, None] @ rots

    def sequence(self) -> SmplSequence:
        mats = self.local_mats()
        go = rot.np_mat_to_aa(rot.yaw_matrix(self.psi) @ mo.BASE @ mats[:, 0])
        bp = rot.np_mat_to_aa(mats[:, 1:])
        transl = np.concatenate([self.root_xy, self.root_z()[:, None]], axis=1)
        return SmplSequence(go, bp, transl, self.p.betas, "neutral")
