"""The frame deadline: a window's trigger frame that its window has not published ``frame_deadline`` seconds after the
frame arrived is published from the latest completed window, as the frames between windows are.

Why: with ``between_frames: latest`` every frame but a window's trigger frame leaves at arrival; the trigger frame
waits for its window, so its latency is the window's (queueing, GIL sharing with the executor, load) and sets the
latency tail. The deadline bounds it: the frame leaves by then from the latest window (pose held, translation
extrapolated, ``live.ledger.claim_from_latest``), and the late window still publishes the frames it has left and
becomes the latest. Publication stays in stamp order and each frame is published once (``Ledger.claim_through``
takes earlier unpublished frames with it, under ``WindowStream.output_lock``).

Owns ``FrameDeadline``: one plain thread and a queue of (due time, job), in submission order (due times only grow,
since frames arrive in order). ``frame_deadline: 0`` or ``between_frames: window`` turns it off (``watch`` queues
nothing); both are read at each ``watch``, so a runtime change applies to the next window. No ROS here.
"""

from __future__ import annotations

import threading
import time
from collections import deque


class FrameDeadline:
    """``watch(job)`` when a window job is submitted; at ``job.arrivals[-1] + frame_deadline`` the thread calls
    ``publish(frames)`` under ``stream.output_lock`` with the job's trigger frame (and earlier unpublished frames)
    from the latest window, unless its window published it already. ``fired`` counts the frames it published,
    ``errors`` the calls of ``publish`` that raised (the thread goes on)."""

    def __init__(self, stream, publish, name: str = "seeme-deadline"):
        self.stream = stream
        self.publish = publish
        self.fired = 0
        self.errors = 0
        self._cv = threading.Condition()
        self._queue: deque = deque()  # (due monotonic time, job)
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def watch(self, job) -> bool:
        """Queue ``job``'s trigger frame for the deadline; False when the deadline is off."""
        cfg = self.stream.cfg
        if cfg.frame_deadline <= 0 or cfg.between_frames != "latest":
            return False
        with self._cv:
            self._queue.append((job.arrivals[-1] + cfg.frame_deadline, job))
            self._cv.notify()
        return True

    def stop(self, timeout: float = 5.0) -> None:
        with self._cv:
            self._stop = True
            self._queue.clear()
            self._cv.notify()
        self._thread.join(timeout)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                due, job = self._queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._cv.wait(wait)
                    continue
                self._queue.popleft()
            with self.stream.output_lock:
                frames_ = self.stream.estimate_from_latest(job)
                if not frames_:
                    continue
                self.fired += len(frames_)
                self.stream.counters.frames_overdue += len(frames_)
                try:
                    self.publish(frames_)
                except Exception:  # noqa: BLE001 - a failed publication must not stop the deadlines
                    self.errors += 1
