"""The headset clock's gate: which frame stamps join the running timeline, which are outliers, and when a run of
outliers is a new timeline.

Rule (``stamp_tolerance`` = tol, ``new_timeline_frames`` = N). Against the last accepted frame (stamp s0, arrival a0),
a frame (s, a) is

- ``duplicate``: s == s0 (ignored, as before);
- ``unstamped``: s == 0 (a header that was never filled; rejected and counted, never a timeline);
- ``accept``: s0 < s <= s0 + max(a - a0, 0) + tol: time moves forward, at most as fast as the wall clock allows
  (an input gap advances both; a replay at a higher rate gains at most its frame period per frame);
- ``outlier``: anything else (backwards, e.g. stamp 0 or 10 s back, or far ahead, e.g. 2038). It is rejected and
  counted; the window is kept. Outliers are also candidates of a new timeline: when N consecutive ones agree with each
  other by the same rule, they are one: a backward one (a looping bag) restarts the window (``restart``), a forward one
  (a gap longer than tol with no wall time to match, e.g. an offline replay) continues it (``join``); either way the
  N frames are then accepted, none is lost.

No ROS, no locks: ``WindowStream.step`` calls ``check`` with its lock held.
"""

from __future__ import annotations

from dataclasses import dataclass, field

NS = 1_000_000_000


@dataclass
class Verdict:
    kind: str  # "accept" | "duplicate" | "unstamped" | "outlier" | "restart" | "join"
    replay: list[tuple[int, float]] = field(default_factory=list)  # restart / join: the earlier candidates, in order


class FrameGate:
    def __init__(self) -> None:
        self.last: tuple[int, float] | None = None  # (stamp_ns, arrival) of the last accepted frame
        self.candidates: list[tuple[int, float]] = []

    def reset(self) -> None:
        self.last = None
        self.candidates = []

    @staticmethod
    def follows(prev: tuple[int, float], stamp_ns: int, arrival: float, tol_s: float) -> bool:
        """``stamp_ns`` (arriving at ``arrival``) continues the timeline whose last frame is ``prev``."""
        s0, a0 = prev
        return s0 < stamp_ns <= s0 + int((max(arrival - a0, 0.0) + tol_s) * NS)

    def check(self, stamp_ns: int, arrival: float, tol_s: float, n_confirm: int) -> Verdict:
        if stamp_ns == 0:
            return Verdict("unstamped")
        if self.last is None:
            self.last = (stamp_ns, arrival)
            return Verdict("accept")
        if stamp_ns == self.last[0]:
            return Verdict("duplicate")
        if self.follows(self.last, stamp_ns, arrival, tol_s):
            self.last = (stamp_ns, arrival)
            self.candidates = []
            return Verdict("accept")
        if self.candidates and not self.follows(self.candidates[-1], stamp_ns, arrival, tol_s):
            self.candidates = []  # the candidates disagree: start over from this one
        self.candidates.append((stamp_ns, arrival))
        if len(self.candidates) < n_confirm:
            return Verdict("outlier")
        replay, self.candidates = self.candidates[:-1], []
        kind = "restart" if stamp_ns < self.last[0] else "join"
        self.last = (stamp_ns, arrival)
        return Verdict(kind, replay)
