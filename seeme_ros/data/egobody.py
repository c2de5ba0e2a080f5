"""EgoBody (Zhang et al., ECCV 2022) release -> per-recording sequences in the SEE-ME evaluation frame, and training
windows like the synthetic data's.

EgoBody is not redistributable: access is requested from its authors (https://egobody.inf.ethz.ch); this module only
reads a local copy of the release. Layout read here (release names):

- ``data_info_release.csv`` (recording_name, scene_name, start_frame, end_frame, body_idx_0 / body_idx_1 = "0 male" /
  "1 female", body_idx_fpv = "<index> <gender>" of the interactee) and ``data_splits.csv`` (columns train, val, test
  listing recordings).
- ``calibrations/<rec>/cal_trans/kinect12_to_world/<scene>.json``: ``{"trans": 4x4}`` master Kinect (12) RGB camera ->
  scene mesh; ``calibrations/<rec>/cal_trans/holo_to_kinect12.json``: HoloLens world -> master Kinect (the
  ``cal_trans`` level is optional).
- ``transf_matrices_all_seqs.pkl``: ``{rec: {"trans_kinect2holo": 4x4, "trans_world2pv": {timestamp: 4x4}}}``,
  HoloLens world -> PV camera per PV timestamp (OpenGL camera axes: x right, y up, looking along -z). Without it, the
  per-frame ``pv2world`` rows of ``egocentric_color/<rec>/<date>/<date>_pv.txt`` and ``holo_to_kinect12.json`` give
  the same transforms.
- ``egocentric_color/<rec>/<date>/PV/<timestamp>_frame_<id:05d>.jpg`` (frame ids are the Kinect frame ids, 30 fps) and
  ``valid_frame.npz`` (imgname, valid: the interactee is visible, >= 6 OpenPose joints).
- ``smpl_{camera_wearer,interactee}_<split>/<rec>/body_idx_<k>/results/frame_<id:05d>/000.pkl`` (SMPL; the SMPL-X
  folders ``smplx_*`` are used when the SMPL ones are missing: their 21 body joints, identity hands), parameters in the
  master Kinect frame.
- ``scene_mesh/<scene>/<scene>.obj``: sampled uniformly (open3d, seeded) into the scene cloud.

Pickles: the per-frame parameter files and ``transf_matrices_all_seqs.pkl`` are pickles of dicts of numpy arrays.
They are read with ``RestrictedUnpickler``, which only resolves numpy's array / scalar / dtype reconstruction
functions (and the codec call Python-2 era numpy pickles use); any other global (a class, ``os.system``, ...) is
refused, so a tampered file cannot run code. Nothing else is unpickled.

Frames. The scene mesh is y up; it becomes z up by ``(x, y, z) -> (x, -z, y)``. Each recording is then expressed,
like the paper, relative to its first egocentric camera, but gravity-aligned as the rest of this package requires
(REP 103, z up): origin at the first PV camera, x along that camera's viewing direction projected on the floor plane
(``body.frames.canonical_frame``). The headset pose is the PV camera with REP 103 body axes (x forward, y left, z up).

SMPL translation. In SMPL, the pelvis is ``J0(betas) + transl`` with J0 about 0.24 m below the template origin, so
moving SMPL parameters between frames needs J0. With the user's SMPL model (``body_model`` from
``body.fk.load_body_model``), J0 is exact and the output parameters use that model's convention; without one,
``SMPL_NEUTRAL_J0`` (the neutral template's pelvis at zero shape, about 2 cm off for other shapes and genders) is used
and the output uses the built-in skeleton's convention (pelvis = transl).
"""

from __future__ import annotations

import codecs
import csv
import json
import pickle
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seeme_ros.body import frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_mat_to_quat_xyzw

FPS = 30.0
SPLITS = ("train", "val", "test")
# Pelvis joint of the SMPL neutral template at zero shape (J_regressor[0] @ v_template), metres, SMPL canonical frame:
# the commonly quoted value, not computed here (no SMPL file ships with this package). Pass the user's SMPL model
# (``body_model``) for exact, shape- and gender-dependent offsets.
SMPL_NEUTRAL_J0 = np.array([-0.00217, -0.24078, 0.02858])
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
# Headset body axes (x forward, y left, z up) in HoloLens PV camera coordinates (OpenGL: x right, y up, -z forward).
HEADSET_IN_PV = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
_FRAME_RE = re.compile(r"^(\d+)_frame_(\d{5})\.jpg$")
_BODY_RE = re.compile(r"^\s*([01])\s+(male|female)\s*$", re.IGNORECASE)


class EgoBodyError(ValueError):
    """The release folder lacks a file this adapter needs, or a file does not parse."""


# ---- restricted unpickling ---------------------------------------------------------------------------------------


def _allowed_globals() -> dict:
    try:  # numpy >= 2
        import numpy._core.multiarray as ma
        import numpy._core.numeric as nu
    except ImportError:  # pragma: no cover - numpy 1.x
        import numpy.core.multiarray as ma
        import numpy.core.numeric as nu
    allowed = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype, ("_codecs", "encode"): codecs.encode}
    for core in ("numpy.core", "numpy._core"):  # pickles name the module of the numpy version that wrote them
        allowed[(f"{core}.multiarray", "_reconstruct")] = ma._reconstruct
        allowed[(f"{core}.multiarray", "scalar")] = ma.scalar
        allowed[(f"{core}.numeric", "_frombuffer")] = nu._frombuffer  # protocol 5 arrays
    return allowed


_ALLOWED_GLOBALS = _allowed_globals()


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickles plain containers of numpy arrays only.

    ``find_class`` resolves numpy's ndarray / scalar / dtype reconstruction (``_reconstruct``, ``scalar``,
    ``_frombuffer``, under both the ``numpy.core`` and the numpy 2 ``numpy._core`` module names) and ``_codecs.encode``
    (how Python-2 era pickles carry raw bytes); every other global raises ``pickle.UnpicklingError``.
    """

    def find_class(self, module: str, name: str):
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"refusing to unpickle global {module}.{name}: only numpy arrays") from None


def load_restricted_pickle(path):
    """Read a pickle of numpy arrays (dicts / lists / tuples of arrays and numbers) with ``RestrictedUnpickler``."""
    path = Path(path)
    with path.open("rb") as f:
        try:
            return RestrictedUnpickler(f, encoding="latin1").load()
        except pickle.UnpicklingError as exc:
            raise EgoBodyError(f"{path}: {exc}") from None
        except (EOFError, ValueError, TypeError, AttributeError) as exc:
            raise EgoBodyError(f"{path}: not a readable pickle of arrays ({type(exc).__name__}: {exc})") from None


# ---- release index -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordingInfo:
    name: str
    scene: str
    start_frame: int
    end_frame: int
    genders: tuple[str, str]  # of body_idx_0, body_idx_1
    interactee_index: int  # body_idx_fpv
    split: str  # "" when data_splits.csv does not list it

    @property
    def wearer_index(self) -> int:
        return 1 - self.interactee_index


def read_release_info(root) -> dict[str, RecordingInfo]:
    """``data_info_release.csv`` (+ ``data_splits.csv`` when present) -> {recording: RecordingInfo}."""
    root = Path(root)
    info_path = root / "data_info_release.csv"
    if not info_path.is_file():
        raise EgoBodyError(f"{root}: no data_info_release.csv (is this the EgoBody release folder?)")
    split_of: dict[str, str] = {}
    splits_path = root / "data_splits.csv"
    if splits_path.is_file():
        with splits_path.open(encoding="utf-8-sig", newline="") as f:
            for row in csv.DictReader(f):
                for split in SPLITS:
                    rec = (row.get(split) or "").strip()
                    if rec:
                        split_of[rec] = split
    out: dict[str, RecordingInfo] = {}
    with info_path.open(encoding="utf-8-sig", newline="") as f:
        for i, row in enumerate(csv.DictReader(f)):
            try:
                rec = row["recording_name"].strip()
                genders = []
                for k in (0, 1):
                    m = _BODY_RE.match(row[f"body_idx_{k}"])
                    if m is None or int(m.group(1)) != k:
                        raise EgoBodyError(f"body_idx_{k} is {row[f'body_idx_{k}']!r}, expected '{k} male|female'")
                    genders.append(m.group(2).lower())
                fpv = _BODY_RE.match(row["body_idx_fpv"])
                if fpv is None:
                    raise EgoBodyError(f"body_idx_fpv is {row['body_idx_fpv']!r}, expected '<0|1> <gender>'")
                out[rec] = RecordingInfo(
                    name=rec, scene=row["scene_name"].strip(), start_frame=int(row["start_frame"]),
                    end_frame=int(row["end_frame"]), genders=(genders[0], genders[1]),
                    interactee_index=int(fpv.group(1)), split=split_of.get(rec, ""),
                )  # fmt: skip
            except (KeyError, ValueError) as exc:
                raise EgoBodyError(f"{info_path}: row {i + 2}: {exc}") from None
    return out


def split_recordings(root, split: str) -> list[str]:
    """Recordings of a split (from data_splits.csv), sorted."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, not {split!r}")
    info = read_release_info(root)
    if not any(r.split for r in info.values()):
        raise EgoBodyError(f"{root}: data_splits.csv is missing or empty; cannot select the {split!r} split")
    return sorted(r for r, i in info.items() if i.split == split)


# ---- per-recording files -----------------------------------------------------------------------------------------


def _json_trans(path: Path) -> np.ndarray:
    try:
        m = np.asarray(json.loads(path.read_text())["trans"], np.float64)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise EgoBodyError(f"{path}: expected a JSON object with a 4x4 'trans' ({exc})") from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise EgoBodyError(f"{path}: 'trans' has shape {m.shape}, expected finite 4x4")
    return m


def _calib(root: Path, rec: str, *parts: str) -> Path:
    for base in (root / "calibrations" / rec / "cal_trans", root / "calibrations" / rec):
        p = base.joinpath(*parts)
        if p.is_file():
            return p
    raise EgoBodyError(f"{root}: missing calibrations/{rec}/cal_trans/{'/'.join(parts)}")


def _pv_dir(root: Path, rec: str) -> Path:
    dirs = sorted(p for p in (root / "egocentric_color" / rec).glob("*") if (p / "PV").is_dir())
    if not dirs:
        raise EgoBodyError(f"{root}: no egocentric_color/{rec}/<date>/PV folder")
    return dirs[0]


def pv_frames(root, rec: str) -> dict[int, tuple[str, Path]]:
    """{frame id: (PV timestamp, image path)} of a recording's egocentric images."""
    out = {}
    for p in (_pv_dir(Path(root), rec) / "PV").iterdir():
        m = _FRAME_RE.match(p.name)
        if m:
            out[int(m.group(2))] = (m.group(1), p)
    return out


_TRANSF_CACHE: dict[Path, dict] = {}


def pv_world_transforms(root, rec: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(kinect12 -> HoloLens world 4x4, {timestamp: HoloLens world -> PV camera 4x4}) of a recording."""
    root = Path(root)
    pkl = root / "transf_matrices_all_seqs.pkl"
    if pkl.is_file():
        key = pkl.resolve()
        if key not in _TRANSF_CACHE:
            data = load_restricted_pickle(pkl)
            if not isinstance(data, dict):
                raise EgoBodyError(f"{pkl}: expected a dict of recordings, got {type(data).__name__}")
            _TRANSF_CACHE[key] = data
        data = _TRANSF_CACHE[key]
        if rec not in data:
            raise EgoBodyError(f"{pkl}: no entry for {rec}")
        try:
            k2h = np.asarray(data[rec]["trans_kinect2holo"], np.float64)
            w2pv = {str(k): np.asarray(v, np.float64) for k, v in dict(data[rec]["trans_world2pv"]).items()}
        except (KeyError, TypeError, ValueError) as exc:
            raise EgoBodyError(f"{pkl}: entry {rec} lacks trans_kinect2holo / trans_world2pv ({exc})") from None
        return k2h, w2pv
    # fallback: the per-frame PV poses of <date>_pv.txt and the HoloLens-Kinect calibration
    k2h = np.linalg.inv(_json_trans(_calib(root, rec, "holo_to_kinect12.json")))
    d = _pv_dir(root, rec)
    txt = d / f"{d.name}_pv.txt"
    if not txt.is_file():
        raise EgoBodyError(f"{root}: neither transf_matrices_all_seqs.pkl nor {txt.relative_to(root)}")
    w2pv = {}
    for line in txt.read_text().splitlines()[1:]:
        vals = line.replace(",", " ").split()
        if len(vals) < 19:
            continue
        w2pv[vals[0]] = np.linalg.inv(np.asarray([float(v) for v in vals[3:19]], np.float64).reshape(4, 4))
    return k2h, w2pv


def valid_frames(root, rec: str) -> dict[int, bool]:
    """{frame id: the interactee is visible} from valid_frame.npz ({} when the file is absent)."""
    p = _pv_dir(Path(root), rec) / "valid_frame.npz"
    if not p.is_file():
        return {}
    with np.load(p, allow_pickle=False) as z:
        names, valid = z["imgname"], z["valid"]
    out = {}
    for n, v in zip(names, valid, strict=True):
        m = _FRAME_RE.match(Path(str(n)).name)
        if m:
            out[int(m.group(2))] = bool(v)
    return out


def _params_dir(root: Path, role: str, split: str, rec: str, body_idx: int) -> tuple[Path, str]:
    for model in ("smpl", "smplx"):
        d = root / f"{model}_{role}_{split}" / rec / f"body_idx_{body_idx}" / "results"
        if d.is_dir():
            return d, model
    raise EgoBodyError(f"{root}: no smpl_{role}_{split}/{rec}/body_idx_{body_idx}/results (nor smplx_...)")


def _vec(d: dict, key: str, n: tuple[int, ...], path: Path) -> np.ndarray:
    if key not in d:
        raise EgoBodyError(f"{path}: no {key!r}")
    v = np.asarray(d[key], np.float64).reshape(-1)
    if v.size not in n or not np.all(np.isfinite(v)):
        raise EgoBodyError(f"{path}: {key!r} has {v.size} values, expected {' or '.join(map(str, n))}")
    return v


def read_body_params(root, role: str, split: str, rec: str, body_idx: int, frame_ids) -> dict[int, dict]:
    """{frame id: {"global_orient" (3,), "body_pose" (69,), "transl" (3,), "betas" (10,)}} for the frames that have a
    parameter file (master Kinect frame, SMPL convention)."""
    root = Path(root)
    d, model = _params_dir(root, role, split, rec, body_idx)
    out = {}
    for fid in frame_ids:
        p = d / f"frame_{fid:05d}" / "000.pkl"
        if not p.is_file():
            continue
        raw = load_restricted_pickle(p)
        if not isinstance(raw, dict):
            raise EgoBodyError(f"{p}: expected a dict of arrays, got {type(raw).__name__}")
        bp = _vec(raw, "body_pose", (69,) if model == "smpl" else (63, 69), p)
        if bp.size == 63:
            bp = np.concatenate([bp, np.zeros(6)])
        betas = np.zeros(10)
        b = np.asarray(raw.get("betas", np.zeros(10)), np.float64).reshape(-1)[:10]
        betas[: b.size] = b
        out[fid] = {
            "global_orient": _vec(raw, "global_orient", (3,), p),
            "body_pose": bp,
            "transl": _vec(raw, "transl", (3,), p),
            "betas": betas,
        }
    return out


_MESH_CACHE: dict[tuple[Path, int, int], np.ndarray] = {}


def scene_points(root, scene: str, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) points sampled uniformly on scene_mesh/<scene>/<scene>.obj (scene mesh frame, y up), seeded."""
    path = Path(root) / "scene_mesh" / scene / f"{scene}.obj"
    key = (path.resolve(), n, seed)
    if key in _MESH_CACHE:
        return _MESH_CACHE[key]
    if not path.is_file():
        raise EgoBodyError(f"{root}: missing scene_mesh/{scene}/{scene}.obj")
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) == 0:
        raise EgoBodyError(f"{path}: no triangles")
    o3d.utility.random.seed(int(seed))
    pts = np.asarray(mesh.sample_points_uniformly(number_of_points=int(n)).points, np.float64)
    _MESH_CACHE[key] = pts
    return pts


# ---- sequences ---------------------------------------------------------------------------------------------------


@dataclass
class EgoBodySequence:
    """One recording in its first-camera evaluation frame (z up). Per headset frame (a PV image with a pose):
    ``wearer`` / ``interactee`` hold every frame, frames without ground truth filled from the nearest frame with it
    (``wearer_valid`` / ``interactee_valid`` say which are real). Fields shared with ``data.synthetic.Episode``:
    fps, wearer, interactee, camera_pos, camera_quat, scene_points, scenario, seed."""

    recording: str
    scene: str
    split: str
    fps: float
    frame_ids: np.ndarray  # (T,) Kinect frame ids
    stamps_ns: np.ndarray  # (T,) (frame id - start_frame) / fps
    image_paths: list[Path]
    wearer: SmplSequence
    interactee: SmplSequence
    camera_pos: np.ndarray  # (T, 3)
    camera_quat: np.ndarray  # (T, 4) xyzw, headset body frame
    scene_points: np.ndarray  # (N, 3) float32
    wearer_valid: np.ndarray  # (T,) bool: wearer ground truth exists
    interactee_valid: np.ndarray  # (T,) bool: interactee parameters exist (and it is visible, if so requested)
    to_eval_frame: np.ndarray  # (4, 4): scene mesh frame -> this sequence's frame
    scenario: str = ""
    seed: int = 0
    interactee_visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (T,) valid_frame.npz
    interactee_has_params: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (T,) ground truth exists

    def __len__(self) -> int:
        return int(self.frame_ids.shape[0])


def _fill(params: dict[int, dict], fids: np.ndarray, gender: str, j0: np.ndarray) -> tuple[SmplSequence, np.ndarray]:
    """Stack per-frame parameters over ``fids`` (nearest available frame fills gaps); transl in the built-in
    convention (pelvis = transl) by adding the data's J0."""
    have = np.array([f in params for f in fids])
    if not have.any():
        raise EgoBodyError("no frame has body parameters")
    idx_have = np.flatnonzero(have)
    pos = np.clip(np.searchsorted(idx_have, np.arange(len(fids))), 0, len(idx_have) - 1)
    left = idx_have[np.clip(pos - 1, 0, len(idx_have) - 1)]
    right = idx_have[pos]
    src = np.where(np.abs(np.arange(len(fids)) - left) <= np.abs(right - np.arange(len(fids))), left, right)
    rows = [params[int(fids[i])] for i in src]
    betas = params[int(fids[idx_have[0]])]["betas"]
    seq = SmplSequence(
        np.stack([r["global_orient"] for r in rows]),
        np.stack([r["body_pose"] for r in rows]).reshape(-1, 23, 3),
        np.stack([r["transl"] for r in rows]) + j0,
        betas,
        gender,
    )
    return seq, have


def _rigid(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, t = T[:3, :3], T[:3, 3]
    u, _, vt = np.linalg.svd(R)  # re-orthonormalise calibration rotations (float32 in the release)
    R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return R, t


def load_sequence(root, recording: str, split: str | None = None, num_scene_points: int = 20000, body_model=None,
                  visible_only: bool = True, seed: int = 0) -> EgoBodySequence:  # fmt: skip
    """Read one recording (see the module docstring for frames and conventions).

    split: the folder suffix of the parameter folders (default: the recording's split from data_splits.csv).
    visible_only: the interactee counts as observed only in frames valid_frame.npz marks visible (as an egocentric
    estimator would see it); False uses every frame with parameters.
    """
    root = Path(root)
    info = read_release_info(root)
    if recording not in info:
        raise EgoBodyError(f"{root}: {recording} is not in data_info_release.csv")
    ri = info[recording]
    split = split or ri.split
    if not split:
        raise EgoBodyError(f"{recording}: unknown split (not in data_splits.csv); pass split=")
    k2w = _json_trans(_calib(root, recording, "kinect12_to_world", f"{ri.scene}.json"))
    k2h, w2pv = pv_world_transforms(root, recording)
    pv = pv_frames(root, recording)
    fids = np.array(sorted(f for f in pv if ri.start_frame <= f <= ri.end_frame and pv[f][0] in w2pv), np.int64)
    if fids.size == 0:
        raise EgoBodyError(f"{recording}: no PV frame with a camera pose in [{ri.start_frame}, {ri.end_frame}]")

    # camera poses in the z-up scene frame
    to_z_up = np.eye(4)
    to_z_up[:3, :3] = Y_UP_TO_Z_UP
    cam_in_scene = [k2w @ np.linalg.inv(k2h) @ np.linalg.inv(w2pv[pv[int(f)][0]]) for f in fids]
    cam_pos_z = np.array([(to_z_up @ c)[:3, 3] for c in cam_in_scene])
    cam_rot_z = np.array([_rigid(to_z_up @ c)[0] @ HEADSET_IN_PV for c in cam_in_scene])
    Rc, oc = frames.canonical_frame(cam_pos_z[0], np_mat_to_quat_xyzw(cam_rot_z[0]))
    to_eval = np.eye(4)
    to_eval[:3, :3], to_eval[:3, 3] = Rc.T, -Rc.T @ oc
    to_eval = to_eval @ to_z_up  # scene mesh -> evaluation frame
    cam_pos = frames.points_to_canonical(cam_pos_z, Rc, oc)
    cam_quat = np_mat_to_quat_xyzw(Rc.T[None] @ cam_rot_z)

    j0_data = SMPL_NEUTRAL_J0 if body_model is None else None
    R_k, t_k = _rigid(to_eval @ k2w)  # master Kinect -> evaluation frame
    bodies = {}
    for role, idx in (("camera_wearer", ri.wearer_index), ("interactee", ri.interactee_index)):
        params = read_body_params(root, role, split, recording, idx, fids)
        if not params:
            raise EgoBodyError(f"{recording}: no {role} parameters in the PV frame range")
        gender = ri.genders[idx]
        j0 = j0_data
        if j0 is None:
            first = next(iter(params.values()))
            j0 = np.asarray(body_model.pelvis_offset(first["betas"]), np.float64)
        seq_k, have = _fill(params, fids, gender, j0)
        seq = frames.sequence_to_frame(seq_k, R_k, t_k)  # built-in convention: every joint moves rigidly
        if body_model is not None:  # back to the user's SMPL model's convention (pelvis = J0 + transl)
            seq.transl = seq.transl - np.asarray(body_model.pelvis_offset(seq.betas), np.float32)
        bodies[role] = (seq, have)
    visible_map = valid_frames(root, recording)
    visible = np.array([visible_map.get(int(f), True) for f in fids])
    inter_valid = bodies["interactee"][1] & (visible if visible_only else True)
    pts = scene_points(root, ri.scene, num_scene_points, seed)
    pts_eval = (pts @ to_eval[:3, :3].T + to_eval[:3, 3]).astype(np.float32)
    return EgoBodySequence(
        recording=recording, scene=ri.scene, split=split, fps=FPS, frame_ids=fids,
        stamps_ns=np.round((fids - ri.start_frame) / FPS * 1e9).astype(np.int64),
        image_paths=[pv[int(f)][1] for f in fids], wearer=bodies["camera_wearer"][0],
        interactee=bodies["interactee"][0], camera_pos=cam_pos.astype(np.float32),
        camera_quat=cam_quat.astype(np.float32), scene_points=pts_eval, wearer_valid=bodies["camera_wearer"][1],
        interactee_valid=inter_valid, to_eval_frame=to_eval, scenario=f"egobody:{recording}", seed=seed,
        interactee_visible=visible, interactee_has_params=bodies["interactee"][1],
    )  # fmt: skip


def load_split(root, split: str, num_scene_points: int = 20000, body_model=None, visible_only: bool = True,
               limit: int | None = None) -> list[EgoBodySequence]:  # fmt: skip
    recs = split_recordings(root, split)
    if limit is not None:
        recs = recs[:limit]
    return [load_sequence(root, r, split, num_scene_points, body_model, visible_only) for r in recs]


# ---- training windows --------------------------------------------------------------------------------------------


def contiguous_segments(seq: EgoBodySequence, min_frames: int) -> list:
    """Runs of consecutive frame ids where the camera, the wearer and the interactee are all present, as
    ``data.windows.EpisodeArrays`` (what ``data.windows.build_windows`` cuts windows from); shorter runs are dropped."""
    from seeme_ros.data.windows import EpisodeArrays

    ok = seq.wearer_valid & seq.interactee_valid
    out = []
    start = None
    for i in range(len(seq) + 1):
        cont = i < len(seq) and ok[i] and (start is None or seq.frame_ids[i] == seq.frame_ids[i - 1] + 1)
        if start is not None and not cont:
            if i - start >= min_frames:
                out.append(EpisodeArrays(
                    fps=seq.fps, wearer=seq.wearer[start:i], interactee=seq.interactee[start:i],
                    camera_pos=seq.camera_pos[start:i], camera_quat=seq.camera_quat[start:i],
                    scene_points=seq.scene_points, scenario=f"{seq.scenario}:{int(seq.frame_ids[start])}",
                    seed=seq.seed,
                ))  # fmt: skip
            start = None
        if i < len(seq) and ok[i] and start is None:
            start = i
    return out


def egobody_windows(sequences: list[EgoBodySequence], cfg, stride: int, noise_variants: int = 0, seed: int = 0):
    """A ``data.windows.WindowSet`` from EgoBody sequences, cut exactly like the synthetic training windows
    (``build_windows``: F-frame windows every ``stride`` frames, canonicalised by ``window.make_window``). Use it
    with ``data.windows.MotionDataset`` / ``ConditionedDataset``."""
    from seeme_ros.data.windows import build_windows

    segments = [s for seq in sequences for s in contiguous_segments(seq, cfg.span)]
    if not segments:
        raise EgoBodyError(f"no gap-free run of {cfg.span} frames in {len(sequences)} sequence(s)")
    return build_windows(segments, cfg, stride, noise_variants=noise_variants, seed=seed)
