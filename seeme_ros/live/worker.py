"""The window thread and the estimator call it makes.

Owns: ``StreamWorker``, one plain thread fed by a one-slot queue (``submit`` never blocks; a waiting window is
replaced by a newer one and counted as superseded), with the per-window timings; ``estimate`` is the one place where
the live settings' names meet the estimator's (``num_inference_steps`` -> ``steps``, ``guidance_scale`` ->
``guidance``; ``num_inference_steps: 0`` = the checkpoint's own ``diffusion.sample_steps``). No ROS here: the node,
the demo and the offline evaluation run the same worker and stream.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

from seeme_ros.live.settings import LiveSettings


def sample_steps(estimator, settings: LiveSettings) -> int:
    """Sampler steps of a window: the setting, or the checkpoint's own when it is 0."""
    return settings.num_inference_steps or estimator.sample_steps


def estimate(estimator, win, settings: LiveSettings, warm_start=None, level=None):
    """One window through the estimator with the live settings (the only translation of names); ``level`` (a
    ``governor.Level``) replaces K and the steps while the governor has stepped down."""
    return estimator.estimate(
        win,
        num_samples=settings.num_samples if level is None else level.num_samples,
        steps=sample_steps(estimator, settings) if level is None else level.steps,
        guidance=settings.guidance_scale,
        seed=settings.seed,
        warm_start=warm_start,
        warm_strength=settings.warm_strength,
        use_camera=settings.use_camera,
    )


def percentile(values, q: float) -> float:
    """q-th percentile of a sequence (NaN when empty)."""
    v = list(values)
    return float(np.percentile(v, q)) if v else math.nan


class StreamWorker:
    """Runs window jobs on one plain thread. ``submit`` never blocks: a waiting job is replaced by a newer one
    (counted in ``superseded``). ``on_result(WindowResult)`` and ``on_error(Exception)`` run on the worker thread;
    ``on_result`` runs under ``stream.output_lock`` (publish there, and take the lock around ``stream.step``)."""

    def __init__(self, stream, estimator, on_result, on_error=None, name: str = "seeme-window"):
        self.stream = stream
        self.estimator = estimator
        self.on_result = on_result
        self.on_error = on_error
        self._cv = threading.Condition()
        self._pending = None
        self._stop = False
        self._busy = False
        self.superseded = 0
        self.errors = 0
        self.inference_ms: deque[float] = deque(maxlen=300)
        self.total_ms: deque[float] = deque(maxlen=300)
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job):
        """Queue ``job``; returns the waiting job it replaced (it will not run), if any."""
        with self._cv:
            old = self._pending
            if old is not None:
                self.superseded += 1
                self.stream.counters.windows_superseded += 1
            self._pending = job
            self._cv.notify()
        return old

    def idle(self) -> bool:
        with self._cv:
            return self._pending is None and not self._busy

    def wait_idle(self, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.idle():
                return True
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
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job, self._pending = self._pending, None
                self._busy = True
            try:
                result = self.stream.compute(job, self.estimator)
                self.stream.observe(job, result)  # graceful degradation (live only)
                with self.stream.output_lock:  # from the ledger's record to the last frame published: in order
                    result = self.stream.commit(result)
                    self.on_result(result)
                if not result.stale:
                    self.inference_ms.append(result.inference_ms)
                    self.total_ms.append(result.total_ms)
            except Exception as exc:  # noqa: BLE001 - a bad window must not kill the worker
                self.errors += 1
                if self.on_error is not None:
                    self.on_error(exc)
            finally:
                with self._cv:
                    self._busy = False
