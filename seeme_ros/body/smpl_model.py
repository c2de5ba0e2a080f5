"""SMPL body model backed by smplx, for users who have their own licensed SMPL model file.

The SMPL model file (``.pkl``) is the user's own, licensed from the Max Planck Institute; this package ships none. It
is the only pickle this package ever loads, and only when the user points at it (``load_body_model(smpl_path)``).
Official files hold chumpy objects (v_template, shapedirs, posedirs) and a scipy sparse J_regressor; unpickling them
needs the ``chumpy`` module (the ``chumpy-fixed`` build imports under numpy 2), after which everything is converted
to plain numpy before smplx sees it.
"""

from __future__ import annotations

import contextlib
import io
import pickle
from pathlib import Path

import numpy as np
import torch

from seeme_ros.body.chain import broadcast_inputs, global_rotations
from seeme_ros.body.rotations import aa_to_mat
from seeme_ros.body.skeleton import NUM_JOINTS, PARENTS

NUM_POSE_BASIS = 9 * (NUM_JOINTS - 1)  # 207
GENDERS = ("neutral", "male", "female")
_OFFICIAL_TAGS = {"neutral": "neutral", "male": "m", "female": "f"}


def resolve_model_file(path, gender: str = "neutral") -> Path:
    """The model file: ``path`` itself, or inside a folder ``SMPL_<GENDER>.pkl`` (smplx naming) or the official
    ``basicmodel_<neutral|m|f>_lbs_*.pkl`` / ``basicModel_<f|m>_lbs_*.pkl``."""
    if gender not in GENDERS:
        raise ValueError(f"SMPL gender must be one of {GENDERS}, not {gender!r}")
    p = Path(path).expanduser()
    if p.is_file():
        return p
    if p.is_dir():
        candidates = [p / f"SMPL_{gender.upper()}.pkl"]
        tag = _OFFICIAL_TAGS[gender]
        candidates += sorted(c for c in p.glob("*.pkl") if c.name.lower().startswith(f"basicmodel_{tag}_lbs"))
        for c in candidates:
            if c.is_file():
                return c
        raise FileNotFoundError(f"no SMPL model file for gender {gender!r} in {p} (looked for {candidates[0].name} "
                                f"and basicmodel_{tag}_lbs_*.pkl)")
    raise FileNotFoundError(f"SMPL model file not found: {p}")


def _to_numpy(value, key: str, path: Path) -> np.ndarray:
    if hasattr(value, "toarray"):  # scipy sparse
        value = value.toarray()
    elif "chumpy" in type(value).__module__:
        value = value.r
    try:
        return np.asarray(value)
    except Exception as exc:  # noqa: BLE001 - report any conversion failure with the file and key
        raise ValueError(f"{path}: SMPL key {key!r} is not an array ({type(value).__name__}: {exc})") from exc


def load_smpl_data(path) -> dict[str, np.ndarray]:
    """Read and check an SMPL-format pickle; every array as plain numpy (chumpy and sparse converted)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = pickle.load(f, encoding="latin1")
    except FileNotFoundError:
        raise
    except ModuleNotFoundError as exc:
        raise ValueError(f"{path}: unpickling needs module {exc.name!r} (official SMPL files need chumpy)") from exc
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means the file is not a usable model
        raise ValueError(f"{path}: not a readable SMPL model pickle ({type(exc).__name__}: {exc})") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: an SMPL model pickle holds a dict, this one holds {type(raw).__name__}")
    missing = [k for k in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")
               if k not in raw]
    if missing:
        raise ValueError(f"{path}: not an SMPL model, missing keys {missing}")
    data = {k: _to_numpy(raw[k], k, path) for k in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights",
                                                     "kintree_table", "f")}
    v = data["v_template"].shape[0] if data["v_template"].ndim == 2 else -1
    expected = {
        "v_template": (v, 3),
        "posedirs": (v, 3, NUM_POSE_BASIS),
        "J_regressor": (NUM_JOINTS, v),
        "weights": (v, NUM_JOINTS),
        "kintree_table": (2, NUM_JOINTS),
    }
    for key, shape in expected.items():
        if data[key].shape != shape:
            raise ValueError(f"{path}: SMPL key {key!r} has shape {data[key].shape}, expected {shape}")
    sd = data["shapedirs"]
    if sd.ndim != 3 or sd.shape[:2] != (v, 3) or sd.shape[2] < 10:
        raise ValueError(f"{path}: SMPL key 'shapedirs' has shape {sd.shape}, expected ({v}, 3, >=10)")
    if data["f"].ndim != 2 or data["f"].shape[1] != 3:
        raise ValueError(f"{path}: SMPL key 'f' has shape {data['f'].shape}, expected (F, 3)")
    parents = data["kintree_table"][0].astype(np.int64)
    if tuple(parents[1:]) != PARENTS[1:]:
        raise ValueError(f"{path}: kintree_table is not the SMPL kinematic tree: parents {parents.tolist()}")
    for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights"):
        data[key] = data[key].astype(np.float64)
        if not np.all(np.isfinite(data[key])):
            raise ValueError(f"{path}: SMPL key {key!r} has non-finite values")
    return data


class _NoExtraJoints(torch.nn.Module):
    """Replaces smplx's vertex joint selector: only the 24 regressed SMPL joints are used here, and the selector
    indexes SMPL-topology vertices (ids up to 6889) that a reduced model does not have."""

    def forward(self, vertices, joints):
        return joints


class SmplxBody:
    """SMPL (smplx.SMPL) with the body-model interface of ``fk.BuiltinSkeleton``.

    ``forward`` returns the 24 SMPL joints (``output.joints[..., :24, :]``: the J regressor's joints carried by the
    kinematic chain, plus ``transl``) and the global rotations of the chain; the root rotates about J0(betas), so the
    pelvis is ``pelvis_offset(betas) + transl``. Runs in the dtype and on the device of ``global_orient``.
    """

    name = "smpl"
    num_joints = NUM_JOINTS

    def __init__(self, path, gender: str = "neutral") -> None:
        import smplx
        from smplx.utils import Struct

        self.path = resolve_model_file(path, gender)
        self.gender = gender
        data = load_smpl_data(self.path)
        with contextlib.redirect_stdout(io.StringIO()):  # smplx prints a warning for 10-component files
            self._model = smplx.SMPL(
                model_path=str(self.path), data_struct=Struct(**data), gender=gender, num_betas=10,
                create_betas=False, create_global_orient=False, create_body_pose=False, create_transl=False,
            )  # fmt: skip
        self._model.vertex_joint_selector = _NoExtraJoints()
        self._model.requires_grad_(False)
        self._j0_regressor = data["J_regressor"][0]
        self._v_template = data["v_template"]
        self._shapedirs = data["shapedirs"][:, :, :10]
        self.parents = tuple(int(p) for p in PARENTS)

    def _model_for(self, ref: torch.Tensor):
        buf = self._model.v_template
        if buf.dtype != ref.dtype or buf.device != ref.device:
            self._model.to(device=ref.device, dtype=ref.dtype)
        return self._model

    def forward(self, global_orient, body_pose, transl, betas):
        go, bp, tr, be, batch = broadcast_inputs(global_orient, body_pose, transl, betas)
        model = self._model_for(go)
        n = int(np.prod(batch)) if len(batch) else 1
        out = model(
            betas=be.reshape(n, 10),
            global_orient=go.reshape(n, 3),
            body_pose=bp.reshape(n, 69),
            transl=tr.reshape(n, 3),
            return_verts=False,
        )
        joints = out.joints[:, :NUM_JOINTS, :].reshape(*batch, NUM_JOINTS, 3)
        local = aa_to_mat(torch.cat([go.unsqueeze(-2), bp], dim=-2))
        return joints, global_rotations(local, self.parents)

    __call__ = forward

    def pelvis_offset(self, betas):
        """J0(betas) = J_regressor[0] @ (v_template + shapedirs @ betas): (..., 3), numpy or torch like ``betas``."""
        if isinstance(betas, torch.Tensor):
            reg = torch.as_tensor(self._j0_regressor, dtype=betas.dtype, device=betas.device)
            vt = torch.as_tensor(self._v_template, dtype=betas.dtype, device=betas.device)
            sd = torch.as_tensor(self._shapedirs, dtype=betas.dtype, device=betas.device)
            return torch.einsum("v,...vc->...c", reg, vt + torch.einsum("vck,...k->...vc", sd, betas))
        b = np.asarray(betas, np.float64)
        shaped = self._v_template + np.einsum("vck,...k->...vc", self._shapedirs, b)
        return np.einsum("v,...vc->...c", self._j0_regressor, shaped)
