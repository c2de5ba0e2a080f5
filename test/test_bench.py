"""seeme-bench: ``live`` with seeme_node in its own process fed from the test process (tiny untrained checkpoint, a
few seconds), ``sweep`` on a tiny grid, and the engine selection. Timings on a shared machine are not asserted; that
every number is measured and printed, and that estimates came back from the other process, is."""

from __future__ import annotations

import json
import math
import os

import pytest
from test_node import ckpt  # noqa: F401 - fixture
from test_stream import tiny_checkpoint

from seeme_ros.cli import bench
from seeme_ros.ros.demo_session import governor_summary, ros_arg_value

# printed only when an onnx engine exists (its absence is printed as a note instead)
ONNX_ROWS = {"window ms, onnx", "eager / onnx"}


def test_bench_live_feeds_a_node_process(ckpt, tmp_path, capsys):  # noqa: F811
    out_json = tmp_path / "live.json"
    rc = bench.main(["live", "--checkpoint", str(ckpt), "--duration", "3", "-p", "num_inference_steps=2",
                     "--engine-repeats", "2", "--json", str(out_json)])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0, out
    lines = out.splitlines()
    assert lines[0].startswith("machine: ") and f"{os.cpu_count()} cores" in lines[0] and "load avg" in lines[0]
    assert lines[1].split() == ["default"]
    onnx = "onnx" in bench.available_engines()[0]
    values = {}
    for _, label, _ in bench.ROWS:
        row = next((ln for ln in lines if ln.startswith(label + " ")), None)
        assert row is not None, f"{label!r} not printed:\n{out}"
        values[label] = row[len(label):].strip()
        if label not in ONNX_ROWS or onnx:
            assert values[label] and values[label] != "-", f"{label!r} has no value:\n{out}"
    if not onnx:
        assert "onnx engine not available" in out
    assert values["DDIM steps"] == "2" and values["window frames"] == "16" and values["weights"] == "given checkpoint"
    assert int(values["frames sent"]) == 90
    assert int(values["estimates"]) >= 80 and int(values["estimates"]) + int(values["missing estimates"]) == 90
    assert int(values["node peak RSS (MB)"]) > 100 and float(values["node CPU % (100 = 1 core)"]) > 0
    assert float(values["window ms, torch (eager)"]) > 0
    row = json.loads(out_json.read_text())["configs"][0]
    assert row["node_pid"] not in (None, os.getpid())  # the node ran in another process
    assert row["latency_p50_ms"] <= row["latency_p95_ms"] <= row["latency_p99_ms"]
    assert row["governor"]["reports"] >= 1 and row["node_errors"] == {}


def test_sweep_tiny_grid(ckpt, tmp_path, capsys):  # noqa: F811
    other = tiny_checkpoint(tmp_path / "tiny20", frames=20, seed=1)
    out = tmp_path / "sweep"
    rc = bench.main(["sweep", "--checkpoint", str(ckpt), "--checkpoint", str(other), "--k", "1", "2", "--steps", "1",
                     "2", "--scene-points", "32", "--base-steps", "2", "--sequences", "1", "--repeats", "2",
                     "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0, text
    doc = json.loads((out / "sweep.json").read_text())
    pts = doc["points"]
    assert {p["axis"] for p in pts} == {"K", "steps", "scene_points", "window_frames"}
    assert sorted(p["window_frames"] for p in pts if p["axis"] == "window_frames") == [16, 20]
    assert [p["K"] for p in pts if p["axis"] == "K"] == [1, 2]
    for p in pts:
        assert p["latency_ms"] > 0 and math.isfinite(p["mpjpe_mm"]) and p["mpjpe_mm"] > 0 and p["windows"] > 0
    assert "only one checkpoint window length" not in text and doc["cpu_model"]
    png = (out / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert "MPJPE mm" in text and "window ms" in text


def test_sweep_rejects_bad_values(ckpt, tmp_path, capsys):  # noqa: F811
    assert bench.main(["sweep", "--checkpoint", str(ckpt), "--k", "0", "--out", str(tmp_path / "o")]) == 2
    assert bench.main(["sweep", "--checkpoint", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert bench.main(["sweep", "--engine", "no_such_engine", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--k 0" in err and "no_such_engine" in err
    assert not (tmp_path / "o").exists()


def test_engines_side_by_side(ckpt):  # noqa: F811
    engines, note = bench.available_engines()
    assert engines[0] == "torch" and (("onnx" in engines) == (note == ""))
    assert bench.load_estimator(str(ckpt), "torch").engine == "torch"
    res = bench.engine_comparison(str(ckpt), 2, 2, 1.0, repeats=2)
    assert res["engines"]["torch"]["median"] > 0 and res["engines"]["torch"]["n"] == 2
    assert ("ratio" in res) == ("onnx" in res["engines"])
    for e in res["engines"].values():  # the estimator's own split of the window, summed for the networks
        p = e["parts"]
        assert set(p) == {"conditions", "sampling", "decode", "package", "total"} and 0 < e["networks"] <= p["total"]
        assert abs(p["conditions"] + p["sampling"] + p["decode"] + p["package"] - p["total"]) < 0.5 * p["total"]


def test_table_marks_missing_values_and_errors():
    rows = [{"config": "default", "weights": "shipped checkpoint", "latency_p95_ms": 12.3},
            {"config": "paper", "error": "boom"}]  # fmt: skip
    table = bench.format_table(rows)
    p95 = next(ln for ln in table.splitlines() if ln.startswith("latency p95 (ms)"))
    assert p95.split()[-2:] == ["12", "-"]
    assert "paper: error: boom" in table


def test_governor_summary_and_ros_args():
    hist = [(0.0, {"sampling level": "0 of 3", "sampling": "K=4 steps=8 stride=1"}),
            (1.0, {"sampling level": "2 of 3", "sampling": "K=1 steps=8 stride=1"}),
            (2.0, {"sampling level": "1 of 3", "sampling": "K=2 steps=8 stride=1", "latency budget (ms)": "33"})]
    g = governor_summary(hist, since=0.5)
    assert (g["level"], g["max_level"], g["levels"], g["reports"]) == (1, 2, 4, 2)
    assert g["sampling"] == "K=2 steps=8 stride=1" and g["at_level_0"] == 0.0 and g["budget_ms"] == 33.0
    assert governor_summary([])["level"] is None
    assert [ros_arg_value(v) for v in (True, 3, 0.5, "/tmp/a b", "1.5")] == ["true", "3", "0.5", "/tmp/a b", "'1.5'"]


@pytest.mark.parametrize("argv", [["live", "--duration", "0"], ["live", "-p", "nonsense"],
                                  ["live", "-p", "no_such_param=1"], ["live", "-p", "num_samples=0"]])
def test_live_arguments_are_checked(argv, capsys):
    assert bench.main(argv) == 2
    assert "error" in capsys.readouterr().err
