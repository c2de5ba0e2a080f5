"""Metrics: hand-computed small cases for each metric, the breakdowns and the accumulator."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from seeme_ros import metrics


def skeleton_frames(t=4, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.5, (t, 24, 3))


def rz(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def facing(yaw_deg: float) -> np.ndarray:
    """Upright SMPL global rotation whose head forward (local +z) points at world heading yaw_deg."""
    return rz(yaw_deg + 90.0) @ Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()


def person(t, head_pos, yaws_deg, pelvis_pos=None):
    """(rots (T, 24, 3, 3), joints (T, 24, 3)) with every joint rotated like the head."""
    yaws = np.broadcast_to(np.asarray(yaws_deg, float), (t,))
    rots = np.stack([np.broadcast_to(facing(y), (24, 3, 3)) for y in yaws])
    joints = np.zeros((t, 24, 3))
    joints[:, metrics.HEAD] = head_pos
    if pelvis_pos is not None:
        joints[:, metrics.PELVIS] = pelvis_pos
    return rots, joints


def test_mpjpe_is_pelvis_aligned():
    gt = skeleton_frames()
    assert metrics.mpjpe(gt + [0.3, -0.2, 1.0], gt) == pytest.approx(0.0, abs=1e-9)
    pred = gt.copy()
    pred[:, 5] += [0.0, 0.024, 0.0]  # one joint of 24 off by 24 mm
    assert metrics.mpjpe(pred, gt) == pytest.approx(1.0)
    pred = gt.copy()
    pred[:, 0] += [0.03, 0.0, 0.0]  # pelvis off by 30 mm: the 23 others are 30 mm off after alignment
    assert metrics.mpjpe(pred, gt) == pytest.approx(23 * 30.0 / 24)
    with pytest.raises(ValueError, match="differ in shape"):
        metrics.mpjpe(gt[:, :22], gt)


def test_translation_error_aligns_each_sequence_by_its_head_at_frame_0():
    gt = skeleton_frames(t=5)
    assert metrics.translation_error(gt + [5.0, 1.0, -2.0], gt) == pytest.approx(0.0, abs=1e-9)
    drift = gt + np.arange(5)[:, None, None] * np.array([0.0, 0.0, 0.01])  # 0, 10, ... 40 mm
    assert metrics.translation_error(drift, gt) == pytest.approx(20.0)
    assert metrics.mpjpe(drift, gt) == pytest.approx(0.0, abs=1e-9)
    # only the head at frame 0 is used for alignment: moving it shifts every frame's pelvis error by that amount
    pred = gt.copy()
    pred[0, metrics.HEAD] += [0.0, 0.05, 0.0]
    assert metrics.translation_error(pred, gt) == pytest.approx(50.0)


def test_orientation_error_frobenius():
    gt = Rotation.random(4, random_state=1).as_matrix()
    assert metrics.orientation_error(gt, gt) == pytest.approx(0.0, abs=1e-9)
    pred = np.stack([rz(90) @ gt[0], rz(90) @ gt[1], rz(180) @ gt[2], rz(180) @ gt[3]])
    # ||I - Rz(90)||_F = sqrt(1 + 1 + 1 + 1) = 2 and ||I - Rz(180)||_F = sqrt(4 + 4) = 2 sqrt(2)
    assert metrics.orientation_error(pred, gt) == pytest.approx((2.0 + 2.0 * np.sqrt(2.0)) / 2)
    # (T, 24, 3, 3) global rotations: the root (joint 0) is used
    full = np.repeat(pred[:, None], 24, axis=1)
    full[:, 1:] = np.eye(3)
    assert metrics.orientation_error(full, np.repeat(gt[:, None], 24, axis=1)) == pytest.approx(1.0 + np.sqrt(2.0))


def test_accel_error_of_a_quadratic_trajectory():
    t = np.arange(6, dtype=float)
    gt = np.zeros((6, 24, 3))
    gt[:, :, 1] = np.linspace(0, 1, 24)
    pred = gt.copy()
    pred[:, 7, 0] += 0.5 * 0.002 * t**2  # joint 7 accelerates at 2 mm / frame^2
    assert metrics.accel_error(pred, gt) == pytest.approx(2.0 / 24)
    assert metrics.accel_error(pred, gt, fps=30) == pytest.approx(2.0 / 24 * 900)
    whole_body = gt + (0.5 * 0.002 * t**2)[:, None, None]  # the pelvis alignment removes a common acceleration
    assert metrics.accel_error(whole_body, gt) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="3 frames"):
        metrics.accel_error(pred[:2], gt[:2])


def test_pa_mpjpe_is_zero_for_a_similar_copy():
    gt = skeleton_frames(t=3, seed=2)
    rots = Rotation.random(3, random_state=3).as_matrix()
    pred = 1.3 * np.einsum("tij,tkj->tki", rots, gt) + [[[0.4, -1.0, 2.0]]]
    assert metrics.pa_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-6)
    assert metrics.mpjpe(pred, gt) > 100.0
    # a reflection is not a rotation: mirrored joints keep a nonzero error
    assert metrics.pa_mpjpe(gt * [-1.0, 1.0, 1.0], gt) > 10.0
    noisy = gt + np.random.default_rng(4).normal(0, 0.02, gt.shape)
    assert 0.0 < metrics.pa_mpjpe(noisy, gt) < metrics.mpjpe(noisy, gt)


def test_window_metrics_keys_and_values():
    gt = skeleton_frames(t=6)
    pred = gt + np.arange(6)[:, None, None] * np.array([0.0, 0.0, 0.01])
    rot = Rotation.random(6, random_state=5).as_matrix()
    out = metrics.window_metrics(pred, gt, rot, rot, fps=30.0)
    assert set(out) == set(metrics.METRIC_KEYS)
    assert out["translation_mm"] == pytest.approx(25.0)
    assert out["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert out["orientation_error"] == pytest.approx(0.0, abs=1e-9)
    assert out["accel_mm_per_s2"] == pytest.approx(out["accel_mm_per_frame2"] * 900.0)


def test_distance_bins_use_horizontal_pelvis_distance():
    t = 3
    _, w = person(t, [0.0, 0.0, 1.6], 0.0, pelvis_pos=[0.0, 0.0, 1.0])
    for dist, expected in [(0.5, "<1"), (1.0, "1-2"), (2.0, "1-2"), (3.0, ">2")]:
        _, i = person(t, [dist, 0.0, 1.6], 180.0, pelvis_pos=[0.0, dist, 5.0])  # height difference ignored
        assert metrics.distance_bin(w, i) == expected


def test_mutual_gaze():
    t = 5
    w_rots, w = person(t, [0.0, 0.0, 1.6], 0.0)
    i_rots, i = person(t, [2.0, 0.0, 1.6], 180.0)
    assert metrics.mutual_gaze(w_rots, w, i_rots, i, 30.0)
    away_rots, _ = person(t, [2.0, 0.0, 1.6], 90.0)  # the interactee looks sideways
    assert not metrics.mutual_gaze(w_rots, w, away_rots, i, 30.0)
    off_rots, _ = person(t, [2.0, 0.0, 1.6], 160.0)  # 20 degrees off
    assert metrics.mutual_gaze(w_rots, w, off_rots, i, 30.0)
    assert not metrics.mutual_gaze(w_rots, w, off_rots, i, 10.0)
    ang_w, ang_i = metrics.gaze_angles_deg(w_rots, w, off_rots, i)
    np.testing.assert_allclose(ang_w, 0.0, atol=1e-6)
    np.testing.assert_allclose(ang_i, 20.0, atol=1e-6)
    # majority of frames: 3 of 5 is mutual, 2 of 4 is not
    mixed_rots, _ = person(t, [2.0, 0.0, 1.6], [180, 180, 180, 90, 90])
    assert metrics.mutual_gaze(w_rots, w, mixed_rots, i, 30.0)
    mixed_rots, _ = person(4, [2.0, 0.0, 1.6], [180, 180, 90, 90])
    assert not metrics.mutual_gaze(w_rots[:4], w[:4], mixed_rots, i[:4], 30.0)


def test_accumulator_averages_every_window_and_buckets():
    acc = metrics.MetricAccumulator()
    acc.add({"mpjpe_mm": 100.0, "orientation_error": 0.2}, distance="<1", gaze_30=True)
    acc.add({"mpjpe_mm": 200.0, "orientation_error": 2.0}, distance="<1", gaze_30=False)  # an outlier still counts
    acc.add({"mpjpe_mm": 600.0, "orientation_error": 0.8}, distance=">2", gaze_30=False)
    assert acc.count == 3
    assert acc.means() == {"mpjpe_mm": 300.0, "orientation_error": pytest.approx(1.0), "count": 3}
    b = acc.breakdown()
    assert b["distance"]["<1"]["mpjpe_mm"] == 150.0 and b["distance"]["<1"]["count"] == 2
    assert b["distance"][">2"]["mpjpe_mm"] == 600.0
    assert b["gaze_30"]["False"]["mpjpe_mm"] == 400.0
    s = acc.summary()
    assert s["all"]["count"] == 3 and s["gaze_30=True"]["mpjpe_mm"] == 100.0
