"""BVH importer on real-world skeletons: family detection, units, rest reference, IK plausibility (real files)."""

from pathlib import Path

import numpy as np
import pytest
import torch

from seeme_ros.body import fk, skeleton
from seeme_ros.data import bvh

REAL = Path("/work/shared/data/real-motion")
BANDAI = REAL / "bandai"
REACTIDLE = REAL / "reactidle" / "003_genuine.bvh"
JI = skeleton.JOINT_INDEX
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="real-motion samples live in /work/shared/data/real-motion")


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _smpl_seq(n=20, height=1.72, seed=0):
    from test_bvh import smooth_motion

    return smooth_motion(n, 30.0, seed, height=height)


def _plausible(person, min_h=1.35, max_h=1.95, max_residual=45.0):
    fit = person.fit
    j, r = fk.sequence_joints(fit.seq)
    floor = bvh.floor_height(j, fit.height_m)
    assert min_h < fit.height_m < max_h
    assert fit.residual_mm < max_residual, fit.summary()
    head_above_floor = j[:, JI["head"], 2] - floor
    assert np.median(head_above_floor) > 0.8 * fit.height_m  # z up, standing
    assert np.median(r[:, JI["head"], 2, 1]) > 0.9  # the head's up axis (local +y) points up (a bow bends it)
    hips = j[:, JI["left_hip"]] - j[:, JI["right_hip"]]
    fwd = np.cross(hips, [0.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    pelvis_fwd = r[:, 0, :, 2]  # SMPL local +z is forward
    assert np.median((pelvis_fwd * fwd).sum(1)) > 0.95  # the pelvis faces where the hips say
    assert np.median((r[:, JI["head"], :, 2] * fwd).sum(1)) > 0.8  # and so, mostly, does the head
    return j, r, floor


@needs_real
@pytest.mark.parametrize("name", ["walk", "bow"])
def test_bandai_files_import(name):
    path = BANDAI / f"dataset-1_{name}_normal_001.bvh"
    person = bvh.load_bvh_person(path)
    m = person.motion
    assert (m.family, m.units, m.height_source) == ("bandai", "cm", "bone lengths")
    assert m.reference.startswith("aligned on frame")  # its rest pose (bones along local x) is not a standing pose
    assert len(person.fit.seq) == 194 if name == "walk" else 137  # 30 fps in, 30 fps out
    j, r, floor = _plausible(person)
    if name == "walk":  # walks forward: the root travels along the pelvis's facing
        move = j[-1, 0, :2] - j[0, 0, :2]
        assert np.linalg.norm(move) > 2.0
        heading = r[:, 0, :2, 2].mean(0)
        assert move @ heading / np.linalg.norm(move) / np.linalg.norm(heading) > 0.9
        assert np.abs(floor) < 0.1  # Bandai stands on y = 0


@needs_real
def test_reactidle_file_imports_with_rest_pose_reference():
    b = bvh.read_bvh(REACTIDLE)
    assert bvh.detect_tpose_frame(b) is None
    assert b.num_frames == 918 and b.fps == pytest.approx(24.0, abs=1e-3)
    assert len(bvh.resample_times(918, b.fps, 30.0)) == 1147  # 38.2 s at 30 fps
    b.motion = b.motion[:150]  # the first 6 s are enough for the fit (and keep the test fast)
    m = bvh.bvh_to_world(b, fps=30.0)
    assert (m.family, m.units, m.reference) == ("rigify", "m", "rest pose")
    assert m.positions.shape[0] == len(bvh.resample_times(150, b.fps, 30.0))
    pmap, rmap = bvh.joint_maps(b.names)
    person = bvh.BvhPerson("003_genuine", m, bvh.retarget(m, position_map=pmap, rotation_map=rmap))
    _plausible(person, max_residual=35.0)


def test_units_are_inferred_and_can_be_overridden(tmp_path):
    seq = _smpl_seq()
    heights = {}
    for unit, scale in (("m", 1.0), ("cm", 0.01), ("inch", 0.0254), ("cmu", bvh.CMU_SCALE)):
        b = bvh.parse_bvh(bvh.smpl_to_bvh(seq, 30.0, scale))
        m = bvh.bvh_to_world(b)
        assert m.units == unit and m.scale == pytest.approx(scale)
        heights[unit] = m.rest_height_m
        np.testing.assert_allclose(m.positions[:, 0], seq.transl, atol=1e-4)
    assert np.ptp(list(heights.values())) < 1e-5
    b = bvh.parse_bvh(bvh.smpl_to_bvh(seq, 30.0, 0.01))
    assert bvh.bvh_to_world(b, scale="m").rest_height_m == pytest.approx(100 * heights["m"])  # override wins
    assert bvh.bvh_to_world(b, scale=0.02).rest_height_m == pytest.approx(2 * heights["m"])
    with pytest.raises(bvh.BvhError, match="units"):
        bvh.bvh_to_world(bvh.parse_bvh(bvh.smpl_to_bvh(seq, 30.0, 0.5)))  # a 3.4 unit person: no unit fits
    with pytest.raises(bvh.BvhError, match="unknown units"):
        bvh.bvh_to_world(b, scale="furlong")


def test_tpose_frame_is_detected_and_rest_pose_used_without_one():
    seq = _smpl_seq(n=25)
    with_t = bvh.parse_bvh(bvh.smpl_to_bvh(seq, 30.0, 0.01, tpose_frame=True))
    without = bvh.parse_bvh(bvh.smpl_to_bvh(seq, 30.0, 0.01, tpose_frame=False))
    assert bvh.detect_tpose_frame(with_t) == 0 and bvh.detect_tpose_frame(without) is None
    a, b = bvh.bvh_to_world(with_t), bvh.bvh_to_world(without)
    assert a.reference == "tpose frame" and b.reference == "rest pose"
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-6)  # the T-pose frame is dropped, nothing else
    fit = bvh.retarget(b, position_map=bvh.SMPL_IDENTITY_MAP, rotation_map=bvh.SMPL_IDENTITY_MAP)
    assert fit.residual_mm < 1.0


def _renamed(text: str, mapping: dict[str, str]) -> str:
    out = []
    for line in text.splitlines():
        tok = line.split()
        if len(tok) == 2 and tok[0] in ("ROOT", "JOINT") and tok[1] in mapping:
            line = line.replace(tok[1], mapping[tok[1]])
        out.append(line)
    return "\n".join(out) + "\n"


DAZ_NAMES = {"pelvis": "hip", "spine1": "abdomen", "spine2": "abdomen2", "spine3": "chest", "neck": "neck",
             "head": "head"}  # fmt: skip
for _side, _s in (("left", "l"), ("right", "r")):
    DAZ_NAMES.update({f"{_side}_hip": f"{_s}Thigh", f"{_side}_knee": f"{_s}Shin", f"{_side}_ankle": f"{_s}Foot",
                      f"{_side}_foot": f"{_s}Toe", f"{_side}_collar": f"{_s}Collar", f"{_side}_shoulder": f"{_s}Shldr",
                      f"{_side}_elbow": f"{_s}ForeArm", f"{_side}_wrist": f"{_s}Hand", f"{_side}_hand": f"{_s}Mid1"})


def test_daz_style_names_are_recognised_and_fit():
    """The Daz-friendly CMU naming (hip / abdomen / chest / lThigh / lShin / ...) on a skeleton whose geometry is
    the built-in one: detected as "daz", fitted with a small residual (spine2 has no Daz counterpart)."""
    seq = _smpl_seq(n=20)
    text = _renamed(bvh.smpl_to_bvh(seq, 30.0, 0.01), DAZ_NAMES)
    b = bvh.parse_bvh(text)
    assert bvh.detect_family(b.names).name == "daz"
    m = bvh.bvh_to_world(b)
    assert (m.family, m.units, m.height_source) == ("daz", "cm", "head top")
    assert m.rest_height_m == pytest.approx(float(skeleton.height_from_betas(seq.betas)), abs=1e-4)
    pmap, rmap = bvh.joint_maps(b.names)
    fit = bvh.retarget(m, position_map=pmap, rotation_map=rmap)
    assert fit.residual_mm < 10.0, fit.summary()
    want, _ = fk.sequence_joints(seq)
    assert np.abs(fit.joints[:, JI["head"]] - want[:, JI["head"]]).max() < 0.03


@needs_real
def test_unknown_skeleton_error_names_the_missing_joints():
    text = (BANDAI / "dataset-1_respond_normal_001.bvh").read_text()
    text = text.replace("JOINT Toes_L", "JOINT ToeBase_Left").replace("JOINT Hand_R", "JOINT Wrist_R")
    with pytest.raises(bvh.BvhError, match=r"closest, bandai, lacks joints \['Hand_R', 'Toes_L'\]"):
        bvh.bvh_to_world(bvh.parse_bvh(text, "x.bvh"))


def test_position_channels_on_any_joint_replace_the_offset():
    text = ("HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n JOINT B\n {\n  OFFSET 10 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n  End Site\n  {\n   OFFSET 5 0 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n"
            "1 2 3 90 0 0 10 0 0 0 0 0\n1 2 3 90 0 0 20 0 0 0 0 0\n")  # fmt: skip
    pos, _ = bvh.parse_bvh(text).forward()
    np.testing.assert_allclose(pos[:, 1], [[1, 12, 3], [1, 22, 3]], atol=1e-9)  # root turned 90 deg about z
    np.testing.assert_allclose(pos[:, 2], [[1, 17, 3], [1, 27, 3]], atol=1e-9)


@needs_real
def test_a_head_bowed_in_every_frame_stays_bowed_without_a_tpose():
    """No T-pose frame (Bandai): the head's reference orientation comes from the neck-to-head bone, so a neck bent
    by 30 deg in every frame (the reference frame included) gives a head bent by about 30 deg, not an upright one."""
    b = bvh.read_bvh(BANDAI / "dataset-1_respond_normal_001.bvh")
    neck = b.index("Neck")
    col = sum(len(c) for c in b.channels[:neck]) + b.channels[neck].index("Zrotation")
    bent = bvh.Bvh(b.names, b.parents, b.offsets, b.channels, b.frame_time, b.motion.copy(), "bent")
    bent.motion[:, col] += 30.0
    heads = []
    for x in (b, bent):
        m = bvh.bvh_to_world(x)
        pmap, rmap = bvh.joint_maps(x.names)
        fit = bvh.retarget(m, position_map=pmap, rotation_map=rmap, iterations=60)
        heads.append(fk.sequence_joints(fit.seq)[1][:, JI["head"]])
    rel = np.swapaxes(heads[0], -1, -2) @ heads[1]
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    assert 20.0 < np.median(angle) < 40.0
