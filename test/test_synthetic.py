"""Synthetic interaction generator: determinism, splits, physical plausibility, relationships and estimator noise."""

import dataclasses
import math

import numpy as np
import pytest

from seeme_ros.body import frames
from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, np_quat_xyzw_to_mat
from seeme_ros.body.skeleton import JOINT_INDEX, height_from_betas
from seeme_ros.data import motion as mo
from seeme_ros.data.synthetic import (
    TALK_INTERACTEE,
    TALK_WEARER,
    SyntheticConfig,
    generate_episode,
    noisy_interactee,
    split_seeds,
)

N_EPISODES = 36
PELVIS, HEAD = 0, 15
L_ANKLE, R_ANKLE = JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]


@pytest.fixture(scope="module")
def cfg() -> SyntheticConfig:
    return SyntheticConfig.from_yaml()


@pytest.fixture(scope="module")
def episodes(cfg):
    """A few dozen episodes with FK of both people (computed once for the module)."""
    out = []
    for seed in range(N_EPISODES):
        ep = generate_episode(seed, cfg)
        jw, rw = sequence_joints(ep.wearer)
        ji, ri = sequence_joints(ep.interactee)
        out.append((ep, (jw, rw), (ji, ri)))
    return out


def _people(item):
    ep, w, i = item
    return (("wearer", ep.wearer, w, 0), ("interactee", ep.interactee, i, 1))


def _heading_angle(rots, joints, other_joints):
    """Angle (deg, per frame) between a body's facing (pelvis +z axis, horizontal) and the direction to the other."""
    fwd = rots[:, PELVIS, :2, 2]
    to = other_joints[:, PELVIS, :2] - joints[:, PELVIS, :2]
    cos = (fwd * to).sum(1) / (np.linalg.norm(fwd, axis=1) * np.linalg.norm(to, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


# ---- config, determinism, splits ----------------------------------------------------------------------------------


def test_same_seed_same_episode_and_seeds_differ(cfg):
    a, b, c = generate_episode(11, cfg), generate_episode(11, cfg), generate_episode(12, cfg)
    for name in ("global_orient", "body_pose", "transl", "betas"):
        np.testing.assert_array_equal(getattr(a.wearer, name), getattr(b.wearer, name))
        np.testing.assert_array_equal(getattr(a.interactee, name), getattr(b.interactee, name))
    np.testing.assert_array_equal(a.camera_pos, b.camera_pos)
    np.testing.assert_array_equal(a.camera_quat, b.camera_quat)
    np.testing.assert_array_equal(a.scene_points, b.scene_points)
    assert a.scenario == b.scenario and a.seed == 11
    assert not np.allclose(a.wearer.transl, c.wearer.transl)
    assert not np.allclose(a.scene_points[:100], c.scene_points[:100])


def test_split_seeds_disjoint_and_bounded(cfg):
    tr, va, te = (set(split_seeds(s, 500, cfg)) for s in ("train", "val", "test"))
    assert len(tr) == len(va) == len(te) == 500
    assert not (tr & va or tr & te or va & te)
    assert split_seeds("val", 3, cfg) == [1_000_000, 1_000_001, 1_000_002]
    with pytest.raises(ValueError):
        split_seeds("train", cfg.splits.size + 1, cfg)
    with pytest.raises(ValueError):
        split_seeds("holdout", 1, cfg)
    bad = dataclasses.replace(cfg, splits=dataclasses.replace(cfg.splits, val_start=10))
    with pytest.raises(ValueError, match="overlap"):
        split_seeds("train", 1, bad)


# ---- shapes and coverage ------------------------------------------------------------------------------------------


def test_shapes_and_finite(episodes, cfg):
    n = cfg.num_frames
    for ep, _, _ in episodes:
        for seq in (ep.wearer, ep.interactee):
            seq.validate()
            assert len(seq) == n
        assert ep.camera_pos.shape == (n, 3) and ep.camera_quat.shape == (n, 4)
        np.testing.assert_allclose(np.linalg.norm(ep.camera_quat, axis=1), 1.0, atol=1e-5)
        assert ep.scene_points.shape == (cfg.scene_points, 3) and ep.scene_points.dtype == np.float32
        assert np.all(np.isfinite(ep.scene_points)) and np.all(np.isfinite(ep.camera_pos))
        assert ep.fps == cfg.fps
        assert ep.frame_labels["talker"].shape == (n,)
        assert ep.frame_labels["wearer_contact"].shape == (n, 2)
        for s in ep.segments:
            assert 0 <= s.start < s.stop <= n
        hw = height_from_betas(ep.wearer.betas)
        assert cfg.height_range[0] - 1e-4 <= hw <= cfg.height_range[1] + 1e-4


def test_scenarios_cover_all_families(episodes):
    phases = {p for ep, _, _ in episodes for p in ep.scenario.split("+")}
    for family in ("approach", "conversation", "side_by_side", "sitting", "handover"):
        assert any(p.startswith(family) for p in phases), (family, phases)
    assert any(p in phases for p in ("sit_down", "stand_up"))
    assert "approach_around" in phases


def test_scene_points_in_room(episodes):
    for ep, _, _ in episodes:
        room = ep.room
        rel = (ep.scene_points.astype(np.float64) - room.world_t) @ room.world_R  # back to the room frame
        assert rel[:, 0].min() > -0.05 and rel[:, 0].max() < room.size[0] + 0.05
        assert rel[:, 1].min() > -0.05 and rel[:, 1].max() < room.size[1] + 0.05
        assert rel[:, 2].min() > -0.05 and rel[:, 2].max() < room.wall_height + 0.05
        on_floor = np.abs(rel[:, 2]) < 0.02
        assert 0.1 < on_floor.mean() < 0.6
        assert 3.5 - 1e-6 <= room.size.min() and room.size.max() <= 9.0 + 1e-6


# ---- physical plausibility ---------------------------------------------------------------------------------------


def test_lowest_sole_on_the_floor(episodes):
    for item in episodes:
        ep = item[0]
        for _, seq, (j, _), _ in _people(item):
            sole = mo.sole_heights(j.astype(np.float64), float(height_from_betas(seq.betas))) - ep.room.floor_z
            np.testing.assert_allclose(sole.min(axis=1), 0.0, atol=0.01)


def test_no_foot_skating_while_walking(episodes):
    """The foot carrying the body (the lower one) does not slide: horizontal ankle speed while walking."""
    speeds, walked = [], 0
    for item in episodes:
        ep = item[0]
        for _, seq, (j, _), k in _people(item):
            walk = ep.frame_labels["walking"][:, k]
            if walk.sum() < 30:
                continue
            walked += 1
            sole = mo.sole_heights(j.astype(np.float64), float(height_from_betas(seq.betas)))
            lower = np.argmin(sole, axis=1)
            ank = j[:, [L_ANKLE, R_ANKLE], :2]
            v = np.linalg.norm(ank[1:] - ank[:-1], axis=-1) * ep.fps  # (T-1, 2)
            stay = lower[1:] == lower[:-1]  # same foot down in both frames (not a foot switch)
            sel = walk[1:] & stay
            speeds.append(v[np.flatnonzero(sel), lower[1:][sel]])
            # and the body does move
            pelvis = j[walk, PELVIS, :2]
            assert np.linalg.norm(pelvis[-1] - pelvis[0]) > 0.5
    assert walked >= 6
    s = np.concatenate(speeds)
    assert np.median(s) < 0.02, np.median(s)
    assert np.percentile(s, 90) < 0.15, np.percentile(s, 90)
    # contact labels: the feet labelled in contact while walking are still
    for item in episodes:
        ep = item[0]
        for name, _, (j, _), k in _people(item):
            c = ep.frame_labels[name + "_contact"]
            walk = ep.frame_labels["walking"][:, k]
            ank = j[:, [L_ANKLE, R_ANKLE], :2]
            v = np.linalg.norm(np.diff(ank, axis=0), axis=-1) * ep.fps
            sel = c[1:] & walk[1:, None]
            if sel.any():
                assert np.median(v[sel]) < 0.05


def test_walking_speed_and_cadence_plausible(episodes, cfg):
    for item in episodes:
        ep = item[0]
        for _, _, (j, _), k in _people(item):
            walk = ep.frame_labels["walking"][:, k]
            idx = np.flatnonzero(walk)
            if len(idx) < 60:
                continue
            mid = idx[len(idx) // 4: 3 * len(idx) // 4]  # steady part of the walk
            v = np.linalg.norm(np.diff(j[mid, PELVIS, :2], axis=0), axis=1).mean() * ep.fps
            assert 0.4 < v < cfg.speed_range[1] * 1.35, v


def test_standing_heights(episodes):
    for item in episodes:
        ep = item[0]
        for name, seq, (j, _), k in _people(item):
            h = float(height_from_betas(seq.betas))
            stand = ~ep.frame_labels["walking"][:, k] & ~ep.frame_labels[name + "_sitting"]
            seat = getattr(ep, name + "_seat")
            if seat is not None:  # sitting down / standing up: only the frames away from the seat
                stand &= np.linalg.norm(j[:, PELVIS, :2] - seat.position[:2], axis=1) > 0.3
            if stand.sum() < 10:
                continue
            head = np.median(j[stand, HEAD, 2]) - ep.room.floor_z
            # built-in skeleton: head joint at 0.885 H when upright; slight knee flex and lean lower it a little
            assert 0.84 * h < head < 0.89 * h, (name, head, h)
            if name == "wearer":
                cam = np.median(ep.camera_pos[stand, 2]) - ep.room.floor_z
                assert h - 0.25 < cam < h - 0.04, (cam, h)


def test_sitting_pelvis_on_the_seat(episodes):
    seen = 0
    for item in episodes:
        ep = item[0]
        for name, seq, (j, _), _ in _people(item):
            sit = ep.frame_labels[name + "_sitting"]
            if not sit.any():
                continue
            seat = getattr(ep, name + "_seat")
            seen += 1
            h = float(height_from_betas(seq.betas))
            pelvis_above_seat = j[sit, PELVIS, 2] - ep.room.floor_z - seat.height
            np.testing.assert_allclose(pelvis_above_seat, mo.SeatSolver.PELVIS_ABOVE_SEAT * h, atol=0.03)
            np.testing.assert_allclose(j[sit, PELVIS, :2], np.broadcast_to(seat.position[:2], (sit.sum(), 2)),
                                       atol=0.02)
            # hips and knees flexed, feet flat on the floor
            bp = seq.body_pose[sit]
            hip_flex = -bp[:, JOINT_INDEX["left_hip"] - 1, 0]
            knee = np.linalg.norm(bp[:, JOINT_INDEX["left_knee"] - 1], axis=1)
            assert np.all((hip_flex > 1.0) & (hip_flex < 1.8)) and np.all((knee > 0.7) & (knee < 1.8))
            # the seated person faces away from the backrest
            fwd = sequence_joints(seq[int(np.flatnonzero(sit)[0])])[1][0, PELVIS, :2, 2]
            assert abs(math.remainder(math.atan2(fwd[1], fwd[0]) - seat.yaw, 2 * math.pi)) < 0.3
    assert seen >= 4


def test_people_keep_out_of_furniture(episodes):
    for item in episodes:
        ep = item[0]
        room = ep.room
        for name, _, (j, _), _ in _people(item):
            seat = getattr(ep, name + "_seat")
            boxes = [b for b in room.boxes if seat is None or b.item != seat.item]
            if not boxes:
                continue
            c = np.array([b.center[:2] for b in boxes])
            half = np.array([b.size[:2] / 2 for b in boxes])
            yaw = np.array([b.yaw for b in boxes])
            d = j[:, PELVIS, None, :2] - c
            local = np.stack([np.cos(yaw) * d[..., 0] + np.sin(yaw) * d[..., 1],
                              -np.sin(yaw) * d[..., 0] + np.cos(yaw) * d[..., 1]], -1)
            dist = np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=-1).min(axis=1)
            sitting = ep.frame_labels[name + "_sitting"]
            # seated at a table the pelvis is close to its edge; elsewhere keep clear
            if (~sitting).any():
                assert dist[~sitting].min() > 0.12, (ep.seed, ep.scenario, name, dist[~sitting].min())


# ---- relationships ------------------------------------------------------------------------------------------------


def test_conversation_distance_and_mutual_facing(episodes, cfg):
    checked = 0
    for ep, (jw, rw), (ji, ri) in episodes:
        first = ep.scenario.split("+")[0]
        for s in ep.segments:
            sl = slice(s.start, s.stop)
            if s.label != "conversation" or ep.frame_labels["wearer_sitting"][sl].any() \
                    or ep.frame_labels["interactee_sitting"][sl].any():
                continue
            d = np.linalg.norm(jw[sl, PELVIS, :2] - ji[sl, PELVIS, :2], axis=1)
            if first == "side_by_side":
                lo, hi = cfg.side_by_side_distance
            elif "handover" in ep.scenario:
                lo, hi = cfg.handover_distance
            else:
                lo, hi = 0.8, 1.8
            assert lo - 0.1 <= d.min() and d.max() <= hi + 0.1, (ep.seed, ep.scenario, d.min(), d.max())
            assert np.median(_heading_angle(rw[sl], jw[sl], ji[sl])) < 35
            assert np.median(_heading_angle(ri[sl], ji[sl], jw[sl])) < 35
            # heads turn to the other's head: the headset looks at the interactee's head most of the time
            cam_rot = np_quat_xyzw_to_mat(ep.camera_quat[sl].astype(np.float64))
            to = ji[sl, HEAD] - ep.camera_pos[sl]
            cos = (cam_rot[:, :, 0] * to).sum(1) / np.linalg.norm(to, axis=1)
            assert np.mean(cos > math.cos(math.radians(25))) > 0.6
            checked += 1
    assert checked >= 8


def test_side_by_side_walking(episodes, cfg):
    seen = 0
    for ep, (jw, _), (ji, _) in episodes:
        for s in ep.segments:
            if s.label != "side_by_side":
                continue
            both = ep.frame_labels["walking"][s.start:s.stop].all(axis=1)
            idx = s.start + np.flatnonzero(both)
            idx = idx[len(idx) // 5:]  # after the start-up
            if len(idx) < 30:
                continue
            seen += 1
            d = np.linalg.norm(jw[idx, PELVIS, :2] - ji[idx, PELVIS, :2], axis=1)
            assert cfg.side_by_side_distance[0] - 0.15 < np.median(d) < cfg.side_by_side_distance[1] + 0.2
            vw = np.diff(jw[idx, PELVIS, :2], axis=0)
            vi = np.diff(ji[idx, PELVIS, :2], axis=0)
            cos = (vw * vi).sum(1) / (np.linalg.norm(vw, axis=1) * np.linalg.norm(vi, axis=1) + 1e-9)
            assert np.median(cos) > 0.9  # same heading
    assert seen >= 2


def test_handover_wrist_meets_hand(episodes):
    seen = 0
    for ep, (jw, _), (ji, _) in episodes:
        hold = ep.frame_labels["handover"]
        if not hold.any():
            continue
        seen += 1
        giver_is_wearer = bool(ep.frame_labels["handover_giver_is_wearer"])
        g_side, r_side = (str(x) for x in ep.frame_labels["handover_sides"])
        giver, recv = (jw, ji) if giver_is_wearer else (ji, jw)
        hand = giver[hold, JOINT_INDEX[g_side + "_hand"]]
        wrist = recv[hold, JOINT_INDEX[r_side + "_wrist"]]
        assert np.linalg.norm(hand - wrist, axis=1).max() < 0.02
        # the meeting point lies between the two people, at about waist to chest height
        mid = 0.5 * (jw[hold, PELVIS] + ji[hold, PELVIS])
        assert np.linalg.norm((hand - mid)[:, :2], axis=1).max() < 0.35
        assert np.all(hand[:, 2] - ep.room.floor_z > 0.75) and np.all(hand[:, 2] - ep.room.floor_z < 1.5)
        # before the hand-over the hands are far apart
        t0 = int(np.flatnonzero(hold)[0])
        before = max(t0 - 45, 0)
        gap = np.linalg.norm(giver[before, JOINT_INDEX[g_side + "_hand"]]
                             - recv[before, JOINT_INDEX[r_side + "_wrist"]])
        assert gap > 0.2
    assert seen >= 3


def test_camera_follows_wearer_head(cfg, episodes):
    exact = dataclasses.replace(cfg, camera_jitter_pos_m=0.0, camera_jitter_rot_deg=0.0)
    ep = generate_episode(3, exact)
    j, r = sequence_joints(ep.wearer)
    pos, quat = frames.headset_pose_from_head(j[:, HEAD], r[:, HEAD])
    np.testing.assert_allclose(ep.camera_pos, pos, atol=1e-4)
    np.testing.assert_allclose(np.abs((ep.camera_quat * quat).sum(1)), 1.0, atol=1e-5)
    # with the default tracking jitter: millimetres and a fraction of a degree off
    ep, (j, r), _ = episodes[3]
    pos, quat = frames.headset_pose_from_head(j[:, HEAD], r[:, HEAD])
    err = np.linalg.norm(ep.camera_pos - pos, axis=1)
    assert 0 < err.mean() < 0.01
    ang = 2 * np.degrees(np.arccos(np.clip(np.abs((ep.camera_quat * quat).sum(1)), -1, 1)))
    assert ang.max() < 1.5


def test_turn_taking_talker_gestures_listener_still(episodes):
    """The wearer's arms move more while the wearer talks than while the interactee talks (anti-correlated)."""
    talk_w, talk_i = [], []
    for ep, (jw, _), _ in episodes:
        talker = ep.frame_labels["talker"]
        still = ~ep.frame_labels["walking"][:, 0] & ~ep.frame_labels["handover"]
        wr = jw[:, [JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]]] - jw[:, [PELVIS]]
        speed = np.linalg.norm(np.diff(wr, axis=0), axis=-1).sum(-1) * ep.fps
        sel_w = (talker[1:] == TALK_WEARER) & still[1:]
        sel_i = (talker[1:] == TALK_INTERACTEE) & still[1:]
        talk_w.append(speed[sel_w])
        talk_i.append(speed[sel_i])
    w, i = np.concatenate(talk_w), np.concatenate(talk_i)
    assert len(w) > 300 and len(i) > 300
    assert np.mean(w) > 2.5 * np.mean(i), (np.mean(w), np.mean(i))


def test_interactee_carries_information_about_the_wearer(episodes):
    """In the wearer's first-frame canonical frame, where the wearer ends up correlates with where the interactee
    is: a linear fit from the interactee's final pelvis predicts the wearer's final pelvis far better than the mean."""
    xw, xi = [], []
    for ep, (jw, _), (ji, _) in episodes:
        R, origin = frames.canonical_frame(ep.camera_pos[0], ep.camera_quat[0])
        xw.append(frames.points_to_canonical(jw[-1, PELVIS], R, origin)[:2])
        xi.append(frames.points_to_canonical(ji[-1, PELVIS], R, origin)[:2])
    xw, xi = np.array(xw), np.array(xi)
    for k in range(2):
        assert np.corrcoef(xw[:, k], xi[:, k])[0, 1] > 0.5
    a = np.c_[xi, np.ones(len(xi))]
    coef, *_ = np.linalg.lstsq(a, xw, rcond=None)
    resid = xw - a @ coef
    r2 = 1 - (resid**2).sum() / ((xw - xw.mean(0)) ** 2).sum()
    assert r2 > 0.5, r2


# ---- interactee estimation noise ----------------------------------------------------------------------------------


def _static_sequence(t: int, distance: float) -> SmplSequence:
    seq = SmplSequence.zeros(t)
    seq.global_orient[:] = [math.pi / 2, 0.0, 0.0]
    seq.transl[:] = [distance, 0.0, 0.0]
    return seq


def test_noisy_interactee_rotation_noise_on_so3(cfg):
    seq = _static_sequence(3000, 2.0)
    # relative rotation angle of every frame (no dropouts, so that no frame holds an earlier one)
    no_drop = dataclasses.replace(cfg.noise, dropout_rate_hz=0.0, fov_deg=0.0)
    noisy, valid = noisy_interactee(seq, np.random.default_rng(1), no_drop)
    assert valid.all()
    truth = np_aa_to_mat(seq.body_pose.astype(np.float64))
    rel = np_aa_to_mat(noisy.body_pose.astype(np.float64)) @ np.swapaxes(truth, -1, -2)
    ang = np.linalg.norm(np_mat_to_aa(rel), axis=-1)
    sigma = math.radians(no_drop.pose_sigma_deg)
    expected = 2 * sigma * math.sqrt(2 / math.pi)  # mean of a Maxwell distribution with per-axis sigma
    assert 0.8 * expected < ang.mean() < 1.2 * expected
    truth_go = np_aa_to_mat(seq.global_orient.astype(np.float64))
    rel_go = np_aa_to_mat(noisy.global_orient.astype(np.float64)) @ np.swapaxes(truth_go, -1, -2)
    ang_go = np.linalg.norm(np_mat_to_aa(rel_go), axis=-1)
    exp_go = 2 * math.radians(no_drop.orient_sigma_deg) * math.sqrt(2 / math.pi)
    assert 0.8 * exp_go < ang_go.mean() < 1.2 * exp_go
    # temporally correlated (smoothed), not white
    d = np.linalg.norm(np.diff(np_mat_to_aa(rel_go), axis=0), axis=-1)
    assert d.mean() < 0.8 * ang_go.mean()
    assert np.abs(noisy.betas - seq.betas).max() > 0


def test_noisy_interactee_translation_grows_with_distance(cfg):
    no_drop = dataclasses.replace(cfg.noise, dropout_rate_hz=0.0, fov_deg=0.0)
    errs = []
    for dist in (1.0, 5.0):
        seq = _static_sequence(3000, dist)
        noisy, _ = noisy_interactee(seq, np.random.default_rng(2), no_drop, camera_pos=np.zeros((3000, 3)))
        e = noisy.transl - seq.transl
        errs.append(e)
        # larger along the viewing ray (x here) than across it
        assert e[:, 0].std() > 1.5 * e[:, 1].std()
    ratio = np.linalg.norm(errs[1], axis=1).mean() / np.linalg.norm(errs[0], axis=1).mean()
    base, per_m = no_drop.transl_sigma_m, no_drop.transl_sigma_per_m
    expected = (base + 5 * per_m) / (base + per_m)
    assert 0.75 * expected < ratio < 1.25 * expected


def test_noisy_interactee_dropouts_and_field_of_view(cfg):
    t = 3000
    seq = _static_sequence(t, 2.0)
    noise = dataclasses.replace(cfg.noise, fov_deg=0.0)
    noisy, valid = noisy_interactee(seq, np.random.default_rng(3), noise)
    expected_missing = noise.dropout_rate_hz * t / 30.0 * np.mean(noise.dropout_frames) / t
    missing = 1 - valid.mean()
    assert 0.3 * expected_missing < missing < 2.5 * expected_missing
    # invalid frames hold the last valid estimate
    for k in np.flatnonzero(~valid[1:]) + 1:
        if valid[:k].any():
            last = np.flatnonzero(valid[:k])[-1]
            np.testing.assert_array_equal(noisy.transl[k], noisy.transl[last])
    # a headset looking along +x sees the person at +x, not one behind it
    cam_pos = np.zeros((t, 3))
    cam_quat = np.tile([0.0, 0.0, 0.0, 1.0], (t, 1))
    fov = dataclasses.replace(cfg.noise, dropout_rate_hz=0.0)
    _, valid = noisy_interactee(seq, np.random.default_rng(4), fov, camera_pos=cam_pos, camera_quat=cam_quat)
    assert valid.all()
    behind = _static_sequence(t, -2.0)
    _, valid = noisy_interactee(behind, np.random.default_rng(4), fov, camera_pos=cam_pos, camera_quat=cam_quat)
    assert not valid.any()


def test_noisy_interactee_deterministic_given_rng(cfg):
    seq = _static_sequence(100, 2.0)
    a, va = noisy_interactee(seq, np.random.default_rng(5), cfg)
    b, vb = noisy_interactee(seq, np.random.default_rng(5), cfg)
    np.testing.assert_array_equal(a.body_pose, b.body_pose)
    np.testing.assert_array_equal(va, vb)
