"""seeme_node as its own process (``python -m seeme_ros.ros.node``, venv python, parent environment) driven by a
client in this process; SIGINT ends it cleanly."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import rclpy
from test_node import Harness, ckpt, stamps_of  # noqa: F401 - fixture


def start_node(ckpt, *extra: str, module="seeme_ros.ros.node") -> subprocess.Popen:  # noqa: F811
    cmd = [sys.executable, "-m", module, "--ros-args", "-p", f"checkpoint:={ckpt}", "-p", "num_inference_steps:=2",
           *extra]  # fmt: skip
    return subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_line(proc: subprocess.Popen, needle: str, timeout: float = 60.0) -> list[str]:
    lines, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            if needle in line:
                return lines
        elif proc.poll() is not None:
            break
    raise AssertionError(f"{needle!r} not seen; output:\n{''.join(lines)}")


def stop(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()


class ClientOnly(Harness):
    """The Harness' driver without an in-process node under test."""

    def __init__(self):
        self.node = rclpy.create_node("unused_placeholder_owner")
        super().__init__(self.node)

    def close(self):
        self.ex.shutdown()
        self.drv.destroy_node()
        self.node.destroy_node()


def test_node_process_round_trip(ckpt):  # noqa: F811
    proc = start_node(ckpt, "-p", "stride:=1")
    rclpy.init()
    h = ClientOnly()
    try:
        wait_for_line(proc, "configured")
        h.wait_connected(20)
        h.send_scene()
        sent = h.stream_frames(30)
        assert h.spin_until(lambda: len(h.estimates) >= 30, 30), len(h.estimates)
        assert stamps_of(h.estimates) == sent
        assert all(e.header.frame_id == "world" and e.used_scene and e.used_interactee for e in h.estimates[-5:])
        assert h.spin_until(lambda: h.last_diag_any().get("clock") == "image", 5)
    finally:
        h.close()
        rclpy.try_shutdown()
        rc = stop(proc)
    assert rc == 0, proc.stdout.read()


def last_diag_any(self):
    from seeme_ros.ros.diagnostics import values_of

    st = [s for d in self.diags for s in d.status]
    return values_of(st[-1]) if st else {}


ClientOnly.last_diag_any = last_diag_any


def test_bad_checkpoint_process_stays_up(tmp_path):
    bad = tmp_path / "not_a_checkpoint"
    bad.mkdir()
    proc = start_node(bad)
    rclpy.init()
    h = ClientOnly()
    try:
        lines = wait_for_line(proc, "configure failed")
        assert "checkpoint file missing" in lines[-1]
        assert h.spin_until(lambda: any(s.level == s.ERROR and "not configured" in s.message
                                        for d in h.diags for s in d.status), 10)  # fmt: skip
        assert proc.poll() is None
    finally:
        h.close()
        rclpy.try_shutdown()
        rc = stop(proc)
    assert rc == 0
