"""Graceful degradation: keep window time within the latency budget by stepping the sampling down, and back up.

Owns the ladder of sampling levels and the rule that moves along it. Level 0 is the configured setting (K samples,
S sampler steps, stride s); each lower level is cheaper: K halved down to 1, then S halved down to 1, then (only with
``between_frames: latest``, where frames between windows leave at once) the stride doubled, at most to 8 and the
window length. After every window the governor looks at the recent window times:

- step down one level when the 90th percentile of the last ``WINDOW`` windows exceeds ``DOWN`` x the budget: the
  time between two windows (stride x frame period; a window that takes longer makes the next one wait), and with
  ``between_frames: window``, where every frame waits for its window, also ``latency_budget``;
- step up one level when the 90th percentile of the last ``UP_WINDOWS`` windows is below ``UP`` x the budget of the
  level above (scaled by the cost ratio of the two levels, so it does not oscillate).

``latency_budget: 0`` turns the governor off. No ROS here; the node reports ``level`` and ``reason`` in /diagnostics.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

WINDOW = 8  # windows looked at before stepping down
UP_WINDOWS = 60  # windows of headroom before stepping up
DOWN = 0.9  # step down when p90 of the window time > DOWN x budget
UP = 0.5  # step up when p90 x (cost ratio of the level above) < UP x its budget


@dataclass(frozen=True)
class Level:
    num_samples: int
    steps: int
    stride: int

    def cost(self) -> float:
        """Relative time of one window: the K samples run as one batch (sub-linear in K), plus a fixed part worth
        about three sampler steps (encoders, decoder, FK; measured, README)."""
        return (self.num_samples**0.5) * (self.steps + 3.0)

    def __str__(self) -> str:
        return f"K={self.num_samples} steps={self.steps} stride={self.stride}"


def ladder(num_samples: int, steps: int, stride: int, max_stride: int) -> list[Level]:
    """Level 0 = the configured setting, then ever cheaper ones."""
    levels = [Level(num_samples, steps, stride)]
    k, s, st = num_samples, steps, stride
    while k > 1:
        k = max(1, k // 2)
        levels.append(Level(k, s, st))
    while s > 1:
        s = max(1, s // 2)
        levels.append(Level(k, s, st))
    while st * 2 <= max_stride and st < 8:
        st *= 2
        levels.append(Level(k, s, st))
    return levels


class Governor:
    def __init__(self, base: Level, max_stride: int, budget_s: float, latency_bound: bool = True):
        self.max_stride = max_stride
        self.latency_bound = latency_bound
        self.levels = ladder(base.num_samples, base.steps, base.stride, max_stride)
        self.budget_s = budget_s
        self.index = 0
        self.reason = ""
        self.changes = 0
        self._times: deque[float] = deque(maxlen=UP_WINDOWS)
        self._lock = threading.Lock()

    @property
    def level(self) -> Level:
        return self.levels[self.index]

    def budget_of(self, level: Level, frame_period_s: float) -> float:
        """The window time this level must stay under: the time between two windows, and with ``between_frames:
        window`` (``latency_bound``) also ``latency_budget``, since every frame then waits for a window. With
        "latest" a frame leaves at arrival or, a trigger frame, when the next one arrives: latency does not wait for
        a window, which only has to be done before the next one is due."""
        between = level.stride * frame_period_s
        return min(self.budget_s, between) if self.latency_bound else between

    def observe(self, window_s: float, frame_period_s: float) -> bool:
        """Record one window's time; True when the level changed (``level`` and ``reason`` say to what and why)."""
        if self.budget_s <= 0:
            return False
        with self._lock:
            self._times.append(window_s)
            budget = self.budget_of(self.level, frame_period_s)
            recent = list(self._times)[-WINDOW:]
            if len(recent) >= WINDOW and self.index + 1 < len(self.levels):
                p90 = float(np.percentile(recent, 90))
                if p90 > DOWN * budget:
                    self.index += 1
                    self.reason = f"window p90 {p90 * 1e3:.0f} ms > {DOWN:.0%} of the {budget * 1e3:.0f} ms budget"
                    return self._changed()
            if len(self._times) >= UP_WINDOWS and self.index > 0:
                up = self.levels[self.index - 1]
                p90 = float(np.percentile(self._times, 90)) * up.cost() / self.level.cost()
                if p90 < UP * self.budget_of(up, frame_period_s):
                    self.index -= 1
                    self.reason = f"headroom: predicted window p90 {p90 * 1e3:.0f} ms at the level above"
                    return self._changed()
            return False

    def _changed(self) -> bool:
        self.changes += 1
        self._times.clear()
        return True
