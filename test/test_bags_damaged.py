"""Bags that did not close or were cut: seeme-record killed with SIGKILL, truncated MCAP, garbage metadata.yaml,
not-a-bag folders, and seeme-record interrupted during start-up. Real recorder, publisher (seeme-replay) and bag files
in both storages; the damaged bag is a one-line error (exit code 2), ``seeme-bag reindex`` rebuilds it, and what it
rebuilds reads back byte-identical and evaluates to the same numbers as the source."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_eval import ckpt, short_episode  # noqa: F401 - fixture
from test_node_process import wait_for_line

from seeme_ros.cli import bag as bag_cli
from seeme_ros.cli import eval as eval_cli
from seeme_ros.cli import replay as replay_cli
from seeme_ros.data import bags
from seeme_ros.eval import bagio
from seeme_ros.eval import inputs as ei

STORAGES = ("mcap", "sqlite3")


def _eval_bag(path: Path, storage: str = "mcap", frames: int = 48) -> Path:
    inp = ei.from_episode(short_episode(1, frames=frames), interactee="noisy", noise_seed=2)
    bagio.write_eval_bag(inp, path, storage)
    return path


def _contents(path, salvage: bool = False) -> dict[str, list[bytes]]:
    """topic -> raw CDR of its messages in bag order."""
    out: dict[str, list[bytes]] = {}
    with bags.BagReader(path, salvage=salvage) as r:
        for t in r.topics():
            out[t] = []
        for m in r.messages():
            out[m.topic].append(m.rawdata)
    return out


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], env=dict(os.environ), capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def _one_line_error(text: str, *needles: str) -> None:
    lines = [x for x in text.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    for n in needles:
        assert n in lines[0], lines[0]


def _eval_json(ckpt, bag, out: Path, *extra: str) -> dict:  # noqa: F811
    argv = ["--bag", str(bag), "--checkpoint", str(ckpt), "--settings", "full", "--steps", "2", "--no-progress",
            "--json", str(out), *extra]  # fmt: skip
    assert eval_cli.main(argv) == 0
    return json.loads(out.read_text())


# --- in-process: what a kill leaves on disk ------------------------------------------------------------------------


@pytest.mark.parametrize("storage", STORAGES)
def test_flush_is_what_survives_a_kill(tmp_path, storage):
    """A copy of the bag folder taken while the writer is still open is exactly what SIGKILL leaves on disk (the
    page cache outlives the process). rosbags alone leaves nothing readable; after ``flush`` every flushed message
    is rebuilt by reindex, byte for byte."""
    src = _contents(_eval_bag(tmp_path / "src", storage))
    msgs = [(t, raw) for t in src for raw in src[t]]
    with bags.BagReader(tmp_path / "src") as r:
        types = {t: i.msgtype for t, i in r.topics().items()}
    w = bags.BagWriter(tmp_path / "live", storage)
    with w:
        for t in src:
            w.add_topic(t, types[t])
        for i, (t, raw) in enumerate(msgs[:100]):
            w.write(t, 1_000 + i, raw)
        shutil.copytree(tmp_path / "live", tmp_path / "unflushed")
        w.flush()
        for i, (t, raw) in enumerate(msgs[100:150]):
            w.write(t, 2_000 + i, raw)
        shutil.copytree(tmp_path / "live", tmp_path / "killed")
    assert not (tmp_path / "killed" / "metadata.yaml").exists()
    problem = bags.diagnose(tmp_path / "killed")
    assert "no metadata.yaml" in problem and "seeme-bag reindex" in problem
    with pytest.raises(bags.BagError, match="no metadata.yaml"):
        bags.BagReader(tmp_path / "killed").__enter__()
    try:  # what rosbags leaves without flush: MCAP not even its header (buffered), sqlite3 no committed row
        left = bags.reindex(tmp_path / "unflushed").messages
    except bags.BagError:
        left = 0
    assert left == 0
    rec = bags.reindex(tmp_path / "killed")
    assert rec.messages == 100 and bags.diagnose(tmp_path / "killed") is None
    want: dict[str, list[bytes]] = {}
    for t, raw in msgs[:100]:
        want.setdefault(t, []).append(raw)
    assert {t: v for t, v in _contents(tmp_path / "killed").items() if v} == want
    with bags.BagReader(tmp_path / "killed") as r:  # timestamps survive too
        assert [m.timestamp_ns for m in r.messages()] == list(range(1_000, 1_100))
    names = {p.name for p in (tmp_path / "killed").iterdir()}
    assert "metadata.yaml" in names and any(n.endswith(".damaged") for n in names)


def test_sqlite3_killed_mid_transaction_keeps_exactly_the_flushed_rows(tmp_path):
    """Big uncommitted rows spill into the db file with a rollback journal beside it: the state a kill in the middle
    of a transaction leaves. Salvage (on a copy: the bag's files are not touched) and reindex keep exactly the flushed
    rows."""
    blob = np.random.default_rng(1).integers(0, 256, 600_000, dtype=np.uint8).tobytes()
    w = bags.BagWriter(tmp_path / "live", "sqlite3")
    with w:
        w.add_topic("/blob", "std_msgs/msg/String")
        for i in range(3):
            w.write("/blob", 10 + i, blob[i:])
        w.flush()
        for i in range(12):  # about 7 MB, past SQLite's 2 MB page cache
            w.write("/blob", 100 + i, blob[: 1000 + i])
        shutil.copytree(tmp_path / "live", tmp_path / "killed")
    killed = tmp_path / "killed"
    files = {p.name: p.read_bytes() for p in killed.iterdir()}
    assert "live.db3-journal" in files, sorted(files)  # the state this test is about
    with bags.BagReader(killed, salvage=True) as r:
        assert [(m.timestamp_ns, m.rawdata) for m in r.messages()] == [(10 + i, blob[i:]) for i in range(3)]
    assert {p.name: p.read_bytes() for p in killed.iterdir()} == files  # salvage worked on a copy
    assert bags.reindex(killed).counts == {"/blob": 3}
    assert [m.rawdata for m in _messages(killed)] == [blob[i:] for i in range(3)]


# --- the recorder killed for real ---------------------------------------------------------------------------------


def _record_replay(tmp_path: Path, src: Path, storage: str, sig: int) -> Path:
    """seeme-record (a process) records seeme-replay (another process) playing ``src``; then ``sig`` ends it."""
    out = tmp_path / "rec"
    rec = subprocess.Popen([sys.executable, "-m", "seeme_ros.cli.record", str(out), "--storage", storage,
                            "--flush-interval", "0.2", "--topics", *sorted(_contents(src))], env=dict(os.environ),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        wait_for_line(rec, "recording to")
        play = _run("seeme_ros.cli.replay", str(src), "--wait-subscribers", "30", "--delay", "1", "--linger", "1")
        assert play.returncode == 0, play.stdout + play.stderr
        time.sleep(1.0)  # past the next flush
    finally:
        rec.send_signal(sig)
        text, _ = rec.communicate(timeout=20)
    assert rec.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 0), text
    assert "Traceback" not in text, text
    return out


@pytest.mark.parametrize("storage,sig", [pytest.param("mcap", signal.SIGTERM, id="mcap-SIGTERM"),
                                         pytest.param("sqlite3", signal.SIGINT, id="sqlite3-SIGINT")])  # fmt: skip
def test_sigint_and_sigterm_recordings_are_complete_and_lossless(tmp_path, storage, sig):
    src = _eval_bag(tmp_path / "src", storage)
    out = _record_replay(tmp_path, src, storage, sig)
    assert bags.diagnose(out) is None
    assert _contents(out) == _contents(src)


@pytest.mark.parametrize("storage", STORAGES)
def test_sigkilled_recording_is_rebuilt_and_evaluates_like_its_source(tmp_path, ckpt, storage, capsys):  # noqa: F811
    src = _eval_bag(tmp_path / "src", storage)
    killed = _record_replay(tmp_path, src, storage, signal.SIGKILL)
    assert not (killed / "metadata.yaml").exists()
    # the damaged bag: one line with the way out, from every tool
    replay = _run("seeme_ros.cli.replay", str(killed))
    assert replay.returncode == 2
    _one_line_error(replay.stderr, "no metadata.yaml", f"seeme-bag reindex {killed}")
    assert eval_cli.main(["--bag", str(killed), "--checkpoint", str(ckpt), "--no-progress"]) == 2
    _one_line_error(capsys.readouterr().err, "no metadata.yaml", "seeme-bag reindex")
    info = _run("seeme_ros.cli.bag", "info", str(killed))
    assert info.returncode == 2 and "seeme-bag reindex" in info.stderr
    # salvage reads it as it is; reindex repairs it for good
    assert _contents(killed, salvage=True) == _contents(src)
    fixed = _run("seeme_ros.cli.bag", "reindex", str(killed))
    assert fixed.returncode == 0 and "rebuilt" in fixed.stdout, fixed.stdout + fixed.stderr
    assert bags.diagnose(killed) is None
    assert _contents(killed) == _contents(src)  # every message, byte for byte, in order
    with bags.BagReader(killed) as r:
        assert r.topics()["/scene/points"].qos[0].durability.name == "TRANSIENT_LOCAL"  # QoS survives for replay
    a = _eval_json(ckpt, src, tmp_path / "src.json")
    b = _eval_json(ckpt, killed, tmp_path / "rebuilt.json")
    assert a["settings"] == b["settings"] and a["settings"]["full"]["windows"] > 0
    again = _run("seeme_ros.cli.replay", str(killed), "--linger", "0")
    assert again.returncode == 0 and f"published {sum(map(len, _contents(src).values()))} messages" in again.stdout


# --- truncated MCAP -----------------------------------------------------------------------------------------------


def test_truncated_mcap_is_an_error_and_salvage_reads_its_complete_chunks(tmp_path, ckpt, capsys):  # noqa: F811
    src = _contents(_eval_bag(tmp_path / "src", frames=60))
    with bags.BagReader(tmp_path / "src") as r:
        info = r.topics()
        msgs = list(r.messages())
    bag = tmp_path / "cut"
    sizes = []  # file size after each flushed chunk of 20 messages
    with bags.BagWriter(bag, "mcap") as w:
        for t in src:
            w.add_topic(t, info[t].msgtype, info[t].qos)
        for i, m in enumerate(msgs):
            w.write(m.topic, m.timestamp_ns, m.rawdata)
            if i % 20 == 19:
                w.flush()
                sizes.append((bag / "cut.mcap").stat().st_size)
    f = bag / "cut.mcap"
    data = f.read_bytes()
    cut = (sizes[5] + sizes[6]) // 2  # in the middle of the 7th chunk
    f.write_bytes(data[:cut])
    complete = 20 * sum(s <= cut for s in sizes)
    assert complete == 120
    problem = bags.diagnose(bag)
    assert "cut.mcap is truncated" in problem and "--salvage" in problem and "seeme-bag reindex" in problem
    # rosbags' own error would be a traceback ("File end magic is invalid"): seeme-eval says it in one line
    assert eval_cli.main(["--bag", str(bag), "--checkpoint", str(ckpt), "--no-progress"]) == 2
    _one_line_error(capsys.readouterr().err, "truncated", "--salvage")
    replay = _run("seeme_ros.cli.replay", str(bag))
    assert replay.returncode == 2
    _one_line_error(replay.stderr, "truncated", "seeme-bag reindex")
    # --salvage: the complete chunks, nothing of the cut one
    res = _eval_json(ckpt, bag, tmp_path / "salvaged.json", "--salvage")
    assert any("salvaged" in n and "120 messages" in n for n in res["notes"]), res["notes"]
    inputs, summary = bagio.read_eval_bag(bag, salvage=True)
    assert summary.salvaged and 0 < summary.frames < 60 and summary.ground_truth < 60
    replay = _run("seeme_ros.cli.replay", str(bag), "--salvage", "--linger", "0")
    assert replay.returncode == 0 and "published 120 messages" in replay.stdout, replay.stdout + replay.stderr
    assert f.read_bytes() == data[:cut]  # salvage never writes to the damaged bag
    assert bag_cli.main(["reindex", str(bag)]) == 0
    back = _contents(bag)
    assert sum(map(len, back.values())) == complete
    assert [(m.topic, m.rawdata) for m in msgs[:complete]] == [(m.topic, m.rawdata) for m in _messages(bag)]
    assert (bag / "cut.mcap.damaged").read_bytes() == data[:cut]
    assert bag_cli.main(["reindex", str(bag)]) == 0 and "nothing to do" in capsys.readouterr().out


def _messages(path):
    with bags.BagReader(path) as r:
        return list(r.messages())


def test_mcap_with_no_complete_record_is_not_readable(tmp_path):
    bag = tmp_path / "stub"
    bag.mkdir()
    (bag / "stub.mcap").write_bytes(bags.MCAP_MAGIC[:5])
    with pytest.raises(bags.BagError, match="no metadata.yaml"):
        bags.BagReader(bag).__enter__()
    with pytest.raises(bags.BagError, match="not a readable MCAP"):
        bags.BagReader(bag, salvage=True).__enter__()
    assert bag_cli.main(["reindex", str(bag)]) == 2
    assert (bag / "stub.mcap").read_bytes() == bags.MCAP_MAGIC[:5] and not (bag / "metadata.yaml").exists()


# --- garbage metadata ---------------------------------------------------------------------------------------------


def _garbage(meta: Path, kind: str) -> None:
    if kind == "binary":
        meta.write_bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8).tobytes())
    elif kind == "not-yaml":
        meta.write_text("rosbag2_bagfile_information: {version: 9, [unclosed\n")
    elif kind == "empty":
        meta.write_text("")
    elif kind == "wrong-mapping":
        meta.write_text("- 1\n- 2\n")
    elif kind == "missing-key":
        text = meta.read_text()
        meta.write_text(text.replace("topics_with_message_count", "topics_with_msg_count"))
    elif kind == "wrong-file":
        meta.write_text(meta.read_text().replace(".mcap", ".gone.mcap").replace(".db3", ".gone.db3"))


@pytest.mark.parametrize("storage", STORAGES)
def test_garbage_metadata_is_an_error_and_reindex_restores_the_bag(tmp_path, ckpt, storage, capsys):  # noqa: F811
    src = _eval_bag(tmp_path / "src", storage, frames=20)
    want = _contents(src)
    for kind in ("binary", "not-yaml", "empty", "wrong-mapping", "missing-key", "wrong-file"):
        bag = tmp_path / kind
        shutil.copytree(src, bag)
        _garbage(bag / "metadata.yaml", kind)
        with pytest.raises(bags.BagError) as err:
            bags.BagReader(bag).__enter__()
        _one_line_error(str(err.value), "metadata.yaml is not valid bag metadata", f"seeme-bag reindex {bag}")
        assert replay_cli.main([str(bag)]) == 2  # fails before ROS starts
        _one_line_error(capsys.readouterr().err, "metadata.yaml")
        assert _contents(bag, salvage=True) == want
        assert bag_cli.main(["reindex", str(bag)]) == 0
        assert _contents(bag) == want, kind
    bag = tmp_path / "binary"
    assert eval_cli.main(["--bag", str(bag / "nothing"), "--checkpoint", str(ckpt), "--no-progress"]) == 2
    _one_line_error(capsys.readouterr().err, "no such bag")


# --- not a bag ----------------------------------------------------------------------------------------------------


def test_not_a_bag_empty_and_missing_folders_are_one_line_errors(tmp_path, ckpt, capsys):  # noqa: F811
    (tmp_path / "empty").mkdir()
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "notes.txt").write_text("hello\n")
    (tmp_path / "fake").mkdir()
    (tmp_path / "fake" / "fake.db3").write_bytes(b"this is not sqlite " * 10)
    (tmp_path / "fake" / "metadata.yaml").write_text("x: 1\n")
    cases = {"empty": "an empty folder", "notabag": "not a rosbag2 bag", "missing": "no such bag",
             "fake": "metadata.yaml"}  # fmt: skip
    for name, needle in cases.items():
        path = str(tmp_path / name)
        assert replay_cli.main([path]) == 2
        _one_line_error(capsys.readouterr().err, needle)
        assert eval_cli.main(["--bag", path, "--checkpoint", str(ckpt), "--no-progress"]) == 2
        _one_line_error(capsys.readouterr().err, needle)
        assert bag_cli.main(["info", path]) == 2
        _one_line_error(capsys.readouterr().err, needle)
    assert replay_cli.main([str(tmp_path / "fake"), "--salvage"]) == 2
    _one_line_error(capsys.readouterr().err, "not a readable rosbag2 sqlite3 file")


# --- seeme-record interrupted during start-up ---------------------------------------------------------------------


def test_record_interrupted_during_start_up_exits_cleanly(tmp_path):
    """SIGINT / SIGTERM at any moment of start-up (importing rclpy, init, node, bag creation, first discovery): exit
    code 0, no traceback, and either no bag or a valid one. A looping publisher keeps topics on the graph.

    Delays count from the recorder's first line, printed once main() has taken the signals over. Before that the
    interpreter is starting and importing the module (60-80 ms here, more on a loaded machine): a SIGINT then is
    Python's own KeyboardInterrupt, as for any Python program."""
    src = _eval_bag(tmp_path / "src", frames=20)
    pub = subprocess.Popen([sys.executable, "-m", "seeme_ros.cli.replay", str(src), "--loop", "--rate", "4"],
                           env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    outcomes = []
    try:
        # seconds after "starting"; None: 6 s after "recording to" (discovery done, messages recorded; 3 s once
        # recorded nothing in a fresh-clone CI run)
        when = [(0.0, signal.SIGINT), (0.1, signal.SIGINT), (0.25, signal.SIGTERM), (0.3, signal.SIGINT),
                (0.6, signal.SIGINT), (1.0, signal.SIGINT), (None, signal.SIGINT)]  # fmt: skip
        for i, (delay, sig) in enumerate(when):
            out = tmp_path / f"rec{i}"
            rec = subprocess.Popen([sys.executable, "-m", "seeme_ros.cli.record", str(out)], env=dict(os.environ),
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
            head = wait_for_line(rec, "seeme-record: starting")
            if delay is None:
                head += wait_for_line(rec, "recording to")
                time.sleep(6.0)
            else:
                time.sleep(delay)
            rec.send_signal(sig)
            text, _ = rec.communicate(timeout=30)
            text = "".join(head) + text
            assert rec.returncode == 0 and "Traceback" not in text and "KeyboardInterrupt" not in text, text
            if out.exists():
                assert "wrote" in text, text
                with bags.BagReader(out) as r:
                    n = sum(t.count for t in r.topics().values())
                outcomes.append(n)
            else:
                assert "no bag written" in text, text
                outcomes.append(None)
    finally:
        pub.terminate()
        pub.wait(20)
    assert outcomes[-1] is not None and outcomes[-1] > 0, outcomes  # it had recorded: a valid bag
