"""seeme-bench live, smoke test: a short run of the default config (tiny untrained checkpoint) in its child process.
Only that every field is printed with a value is checked; timings on a shared machine are not asserted."""

from __future__ import annotations

import re

from test_node import ckpt  # noqa: F401 - fixture

from seeme_ros.cli import bench


def test_bench_live_prints_every_field(ckpt, capsys):  # noqa: F811
    rc = bench.main(["live", "--config", "default", "--checkpoint", str(ckpt), "--duration", "2",
                     "-p", "num_inference_steps=2"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0, out
    lines = out.splitlines()
    assert lines[0].split() == ["default"]
    for _, label, _ in bench.ROWS:
        row = next((ln for ln in lines if ln.startswith(label + " ")), None)
        assert row is not None, f"{label!r} not printed:\n{out}"
        value = row[len(label):].strip()
        assert value and value != "-", f"{label!r} has no value:\n{out}"
    values = {label: lines[k][len(label):].strip() for k, (_, label, _) in enumerate(bench.ROWS, start=1)}
    assert values["DDIM steps"] == "2" and values["window frames"] == "16"
    assert int(values["frames sent"]) == 60 and int(values["estimates"]) >= 58
    assert re.fullmatch(r"\d+", values["peak RSS (MB)"]) and int(values["peak RSS (MB)"]) > 100
    assert values["weights"] == "given checkpoint"
    assert "machine: " in out


def test_table_marks_missing_values_and_errors():
    rows = [{"config": "default", "weights": "shipped checkpoint", "latency_p95_ms": 12.3},
            {"config": "paper", "error": "boom"}]  # fmt: skip
    table = bench.format_table(rows)
    p95 = next(ln for ln in table.splitlines() if ln.startswith("latency p95 (ms)"))
    assert p95.split()[-2:] == ["12", "-"]
    assert "paper: error: boom" in table
