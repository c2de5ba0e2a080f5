"""Self-published /diagnostics (diagnostic_updater is not available as a wheel): rate meters and a status builder."""

from __future__ import annotations

import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header


class RateMeter:
    """Message rate over the last ``window_s`` seconds and the age of the last message (monotonic clock)."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self._t: deque[float] = deque(maxlen=10_000)
        self.last: float | None = None
        self.count = 0

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self._t.append(now)
        self.last = now
        self.count += 1

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()
        if len(self._t) < 2:
            return 0.0
        span = max(now - self._t[0], self._t[-1] - self._t[0])
        return (len(self._t) - 1) / span if span > 0 else 0.0

    def age(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        return float("inf") if self.last is None else now - self.last


class DiagnosticsReport:
    """One DiagnosticStatus: the worst level raised wins; messages are joined."""

    def __init__(self, name: str, hardware_id: str):
        self.name = name
        self.hardware_id = hardware_id
        self.level = DiagnosticStatus.OK
        self.messages: list[str] = []
        self.values: list[KeyValue] = []

    def _raise(self, level: bytes, message: str) -> None:
        self.level = max(self.level, level)
        self.messages.append(message)

    def warn(self, message: str) -> None:
        self._raise(DiagnosticStatus.WARN, message)

    def error(self, message: str) -> None:
        self._raise(DiagnosticStatus.ERROR, message)

    def add(self, key: str, value: str) -> None:
        self.values.append(KeyValue(key=key, value=value))

    def status(self) -> DiagnosticStatus:
        return DiagnosticStatus(
            level=self.level,
            name=self.name,
            message="; ".join(self.messages) or "ok",
            hardware_id=self.hardware_id,
            values=self.values,
        )

    def array(self, stamp) -> DiagnosticArray:
        return DiagnosticArray(header=Header(stamp=stamp), status=[self.status()])


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}
