"""Scene clouds prepared off the caller's thread, at a bounded rate, so that scene updates never delay estimates.

``SceneFeed.submit(load)`` is O(1) on the caller's (the executor's) thread: it only keeps ``load``, a callable that
returns the cloud as (N, 3) world points (message parsing, frame change) or raises ``ValueError`` with a reason. One
plain thread runs the newest waiting ``load`` at most once per ``min_interval()`` seconds (older waiting clouds are
skipped and counted), skips a cloud equal to the current one (a latched cloud re-sent, a driver re-publishing the
same map: counted as unchanged; equality by a BLAKE2 digest of the points), voxel-downsamples it
(``live.scene.prepare``) and hands points and prepared cloud to ``WindowStream.set_prepared_scene``. Windows then crop
an already prepared cloud. No ROS here.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Callable

import numpy as np

from seeme_ros.live import scene


class SceneFeed:
    def __init__(self, stream, min_interval: Callable[[], float], on_error: Callable[[Exception], None] | None = None,
                 name: str = "seeme-scene"):  # fmt: skip
        self.stream = stream
        self.min_interval = min_interval
        self.on_error = on_error
        self.submitted = 0
        self.prepared = 0
        self.skipped = 0  # replaced by a newer cloud before being prepared
        self.unchanged = 0
        self.rejected = 0
        self.prepare_ms: list[float] = []
        self._cv = threading.Condition()
        self._pending: Callable[[], np.ndarray] | None = None
        self._busy = False
        self._stop = False
        self._digest = b""
        self._last_done = -float("inf")
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, load: Callable[[], np.ndarray]) -> None:
        with self._cv:
            if self._pending is not None:
                self.skipped += 1
            self._pending = load
            self.submitted += 1
            self._cv.notify()

    def idle(self) -> bool:
        with self._cv:
            return self._pending is None and not self._busy

    def wait_idle(self, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.idle():
            time.sleep(0.005)
        return self.idle()

    def stop(self, timeout: float = 10.0) -> None:
        with self._cv:
            self._stop = True
            self._pending = None
            self._cv.notify()
        self._thread.join(timeout)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (self._pending is None or self._wait_s() > 0):
                    self._cv.wait(timeout=self._wait_s() if self._pending is not None else None)
                if self._stop:
                    return
                load, self._pending = self._pending, None
                self._busy = True
            try:
                self._prepare(load)
            except ValueError as exc:  # the cloud's own fault: rejected, the current scene stays
                self.rejected += 1
                if self.on_error is not None:
                    self.on_error(exc)
            finally:
                with self._cv:
                    self._busy = False
                    self._last_done = time.monotonic()

    def _wait_s(self) -> float:
        return self._last_done + float(self.min_interval()) - time.monotonic()

    def _prepare(self, load) -> None:
        t0 = time.perf_counter()
        pts = np.ascontiguousarray(np.asarray(load(), np.float32).reshape(-1, 3))
        digest = hashlib.blake2b(pts.data, digest_size=16).digest()
        if digest == self._digest and self.stream.has_scene:
            self.unchanged += 1
            return
        pcd = scene.prepare(pts, self.stream.cfg.scene_downsample_points)
        self.stream.set_prepared_scene(pts, pcd)
        self._digest = digest
        self.prepared += 1
        self.prepare_ms = [*self.prepare_ms[-99:], (time.perf_counter() - t0) * 1e3]
