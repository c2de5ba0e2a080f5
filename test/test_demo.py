"""seeme-demo end to end (tiny untrained checkpoint, a few seconds of stream) and its building blocks.

The synthetic run is the user's path: seeme_node in its own process, its counters read back from /diagnostics. Its
output folder is shared by the bag-replay test (``--bag`` on the recorded bag), which runs the node on the test
process's executor (``--in-process``), as does the no-estimate test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from seeme_msgs.msg import InteracteeBody, SmplParams
from sensor_msgs.msg import Image
from test_node import ckpt  # noqa: F401 - fixture

from seeme_ros.body import frames
from seeme_ros.body.rotations import np_aa_to_mat, np_quat_xyzw_to_mat
from seeme_ros.cli import demo
from seeme_ros.data.bags import BagReader, BagWriter
from seeme_ros.eval.session_score import consecutive_runs
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import demo_nodes as dn
from seeme_ros.ros import qos
from seeme_ros.ros.demo_session import node_parameters
from seeme_ros.sim import headset
from seeme_ros.sim.interactee import to_headset
from seeme_ros.sim.world import synthetic_source

SEED, DURATION = 3, 2.5
SUMMARY_KEYS = ("frames_sent", "estimates_received", "missing", "estimate_rate_hz", "latency_ms", "node_latency_ms",
                "metrics", "checkpoint", "settings", "node", "recorded", "figures")  # fmt: skip


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory, ckpt):  # noqa: F811
    out = tmp_path_factory.mktemp("demo") / "run"
    # no graceful degradation: on a loaded machine its larger strides would leave the last frames without a window
    rc = demo.main(["--checkpoint", str(ckpt), "--duration", str(DURATION), "--seed", str(SEED), "--scenario",
                    "conversation", "--out", str(out), "--no-progress", "-p", "latency_budget=0"])  # fmt: skip
    return rc, out


def test_synthetic_demo_records_scores_and_plots(synthetic_run):
    rc, out = synthetic_run
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    for key in SUMMARY_KEYS:
        assert key in s, key
    n = int(round(DURATION * 30))
    assert s["mode"] == "synthetic" and s["frames_sent"] == n and s["settings"]["node_in_process"] is False
    assert s["node"]["frames"] == n and s["node"]["windows_done"] > 0 and s["node"]["inference_ms_p50"] > 0
    assert s["node"]["diagnostics"]["checkpoint"] == s["checkpoint"] and s["checkpoint"].startswith("tiny:")
    assert s["source"]["scenario"].startswith("conversation") and s["source"]["interactee_frame"] == "headset"
    # best-effort images on a loaded 2-core machine may lose one or two frames; nothing else may be missing
    assert s["missing"] <= 2 and s["estimates_received"] == s["frames_sent"] - s["missing"]
    assert s["duplicate_estimates"] == 0 and s["unexpected_estimates"] == 0
    assert s["node"]["frames_published"] == s["estimates_received"] and s["node"]["errors"] == {}
    lat = s["latency_ms"]
    assert lat["frames"] > 0 and 0 < lat["p50"] <= lat["p95"] <= lat["p99"] <= lat["max"]
    m = s["metrics"]
    assert m["frames"] == s["estimates_received"]
    assert np.isfinite(m["per_frame"]["mpjpe_mm"]) and m["per_frame"]["mpjpe_mm"] > 0
    assert m["windows"]["window_frames"] == 16 and m["windows"]["count"] >= 2  # tiny checkpoint: F = 16
    assert sum(v["count"] for v in m["by_distance"].values()) == m["windows"]["count"]  # interactee ground truth
    assert s["used_interactee_fraction"] > 0.5 and s["used_scene_fraction"] == 1.0
    for name in ("skeletons.png", "error.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    assert s["figures"] == ["skeletons.png", "error.png"]

    with BagReader(out / "bag") as r:
        topics = r.topics()
        assert (out / "bag" / "bag.mcap").is_file()
        assert topics[dn.GROUND_TRUTH_TOPIC].count == n and topics[dn.INTERACTEE_TRUTH_TOPIC].count == n
        assert topics["/headset/image"].count == n and topics["/headset/pose"].count == n
        assert topics["/wearer/estimate"].count == s["estimates_received"]
        assert topics["/scene/points"].count == 1
        assert topics["/scene/points"].qos[0].durability.name == "TRANSIENT_LOCAL"
        assert topics["/headset/image"].qos[0].reliability.name == "BEST_EFFORT"
        assert topics["/wearer/ground_truth"].msgtype == "seeme_msgs/msg/SmplParams"
        gt = [deserialize_message(m.rawdata, SmplParams) for m in r.messages([dn.GROUND_TRUTH_TOPIC])]
        bodies = [deserialize_message(m.rawdata, InteracteeBody) for m in r.messages(["/interactee/body"])]
        img = deserialize_message(next(r.messages(["/headset/image"])).rawdata, Image)
    # the recorded ground truth is the episode's wearer, one message per headset frame, stamps 1/30 s apart
    src = synthetic_source(SEED, DURATION, "conversation")
    stamps = np.array([cv.stamp_to_ns(g.header.stamp) for g in gt])
    assert np.allclose(np.diff(stamps), 1e9 / 30, atol=1)
    np.testing.assert_allclose(np.array([g.transl for g in gt]), src.wearer.transl[:n], atol=1e-5)
    assert all(g.header.frame_id == "world" for g in gt)
    # the interactee goes out in the headset frame, only for frames the simulated estimator tracked
    assert len(bodies) == int(src.interactee_valid[:n].sum()) and {b.header.frame_id for b in bodies} == {"headset"}
    assert img.encoding == "mono8" and (img.width, img.height) == headset.IMAGE_SIZE and max(img.data) > 0


def test_bag_replay_is_scored_against_recorded_ground_truth(synthetic_run, tmp_path, ckpt):  # noqa: F811
    rc, first = synthetic_run
    assert rc == 0
    out = tmp_path / "replay"
    assert demo.main(["--bag", str(first / "bag"), "--checkpoint", str(ckpt), "--out", str(out), "--no-progress",
                      "--in-process"]) == 0  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    with BagReader(first / "bag") as r:
        n_images = r.topics()["/headset/image"].count
    assert s["mode"] == "bag" and s["frames_sent"] == n_images
    assert set(s["source"]["topics_replayed"]) == {*demo.INPUT_TOPICS, dn.GROUND_TRUTH_TOPIC,
                                                   dn.INTERACTEE_TRUTH_TOPIC}
    assert s["missing"] <= 2 and s["metrics"]["frames"] == s["estimates_received"] > 0
    with BagReader(out / "bag") as r:
        topics = r.topics()
    assert topics[dn.GROUND_TRUTH_TOPIC].count == n_images and topics["/wearer/estimate"].count > 0


def test_bad_checkpoint_fails_with_a_message(tmp_path, capsys):
    empty = tmp_path / "not_a_checkpoint"
    empty.mkdir()
    rc = demo.main(["--checkpoint", str(empty), "--duration", "1", "--out", str(tmp_path / "o"), "--no-progress"])
    assert rc == 2
    assert "did not configure" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written, no empty folder left behind


def test_no_estimate_is_a_failure(tmp_path, ckpt, capsys):  # noqa: F811
    """A bag shorter than one window: the node never estimates, the demo says so and exits 1."""
    bag = tmp_path / "short"
    with BagWriter(bag, "mcap") as w:
        w.add_topic("/headset/image", "sensor_msgs/msg/Image", [qos.qos_to_bag(qos.IMAGE)])
        for i in range(5):
            t = 1_700_000_000_000_000_000 + i * 33_333_333
            img = Image(header=cv.make_header(t, "headset_optical"), height=2, width=2, encoding="mono8", step=2)
            img.data = bytes(4)
            w.write("/headset/image", t, serialize_message(img))
    rc = demo.main(["--bag", str(bag), "--checkpoint", str(ckpt), "--out", str(tmp_path / "o"), "--no-progress",
                    "--in-process"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 1 and "no estimates received" in err and "frames in" in err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["frames_sent"] == 5 and s["estimates_received"] == 0 and s["metrics"] is None


def test_arguments_are_checked(tmp_path, capsys):
    with pytest.raises(SystemExit):
        demo.parse_args(["--scenario", "dancing"])
    with pytest.raises(SystemExit):
        demo.parse_args(["--duration", "0"])
    occupied = tmp_path / "o"
    occupied.mkdir()
    (occupied / "x").write_text("")
    assert demo.main(["--out", str(occupied), "--no-progress"]) == 2
    assert demo.main(["--out", str(tmp_path / "p"), "-p", "no_such_param=1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "no_such_param" in err
    assert node_parameters(None, {"guidance_scale": 2})["guidance_scale"] == 2.0


# --- building blocks -----------------------------------------------------------------------------------------------


def test_to_headset_matches_per_frame_rigid_maps():
    src = synthetic_source(1, 1.0)
    cam = to_headset(src.interactee, src.camera_pos, src.camera_quat)
    for i in (0, 7, 29):
        Rt = np_quat_xyzw_to_mat(src.camera_quat[i]).T
        ref = frames.sequence_to_frame(src.interactee[i], Rt, -Rt @ src.camera_pos[i])
        np.testing.assert_allclose(cam.transl[i], ref.transl[0], atol=1e-5)
        np.testing.assert_allclose(np_aa_to_mat(cam.global_orient[i]), np_aa_to_mat(ref.global_orient[0]), atol=1e-5)


def test_cdr_stamp_without_deserializing():
    t = 1_700_000_123_456_789_012
    for msg in (Image(header=cv.make_header(t, "x")), SmplParams(header=cv.make_header(t, "world"))):
        assert dn.cdr_stamp_ns(serialize_message(msg)) == t


def test_render_image_sees_what_is_in_front():
    cam_pos, cam_quat = np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.0, 0.0, 1.0])  # looking along +x
    front = np.array([[3.0, 0.0, 1.5]])
    img = headset.render_image(front, cam_pos, cam_quat)
    w, h = headset.IMAGE_SIZE
    assert img.shape == (h, w) and img[h // 2, w // 2] > 0 and img.sum() == img[h // 2, w // 2]
    assert headset.render_image(-front, cam_pos, cam_quat).sum() == 0  # behind the camera
    near, far = headset.render_image(np.array([[1.0, 0, 1.5]]), cam_pos, cam_quat), img
    assert near.max() > far.max()  # nearer is brighter


def test_runs_split_at_gaps_and_masks():
    idx = np.array([0, 1, 2, 4, 5, 6, 7])
    mask = np.array([True, True, True, True, False, True, True])
    assert [r.tolist() for r in consecutive_runs(idx, mask)] == [[0, 1, 2], [3], [5, 6]]
