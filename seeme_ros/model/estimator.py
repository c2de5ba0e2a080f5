"""Inference: one canonical window (`window.WindowInputs`) -> K sampled wearer motions, their mean and spread.

No ROS here. `Estimator.from_checkpoint(path=None)` loads the shipped checkpoint (seeme_ros/checkpoints/default).
Everything returned is in the window's canonical frame; `window.window_to_world` maps a sequence back to the world.
"""

from __future__ import annotations

import hashlib
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from seeme_ros.body.fk import BuiltinSkeleton, fk_numpy
from seeme_ros.body.params import NUM_BETAS, SmplSequence
from seeme_ros.body.rotations import nearest_rotation, np_mat_to_aa
from seeme_ros.model import SeeMe
from seeme_ros.model.checkpoint import checkpoint_id, load_checkpoint, resolve
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.model.engine import ENGINES, TorchNets, unconverged
from seeme_ros.model.sampling import NumpySampler
from seeme_ros.window import WindowInputs


class SmplSamples:
    """K SMPL sequences as stacked arrays (canonical frame): global_orient (K, F, 3), body_pose (K, F, 23, 3), transl
    (K, F, 3), betas (10,). ``from_rotmats`` keeps the decoder's local rotation matrices and converts them to
    axis-angle on first use (K x F x 24 conversions, 2.5 ms at K = 4: paid only by callers that read the hypotheses'
    parameters, e.g. ``publish_samples`` or best-of-K, not by every live window)."""

    def __init__(self, global_orient: np.ndarray, body_pose: np.ndarray, transl: np.ndarray, betas: np.ndarray):
        self._aa = (global_orient, body_pose)
        self._rotmats: np.ndarray | None = None
        self.transl = transl
        self.betas = betas

    @classmethod
    def from_rotmats(cls, rotmats: np.ndarray, transl: np.ndarray, betas: np.ndarray) -> SmplSamples:
        """rotmats (K, F, 24, 3, 3) local rotations, root first."""
        out = cls(None, None, transl, betas)
        out._rotmats = rotmats
        return out

    def _axis_angle(self) -> tuple[np.ndarray, np.ndarray]:
        if self._aa[0] is None:
            aa = np_mat_to_aa(self._rotmats)
            self._aa = (aa[:, :, 0], aa[:, :, 1:])
        return self._aa

    @property
    def global_orient(self) -> np.ndarray:
        return self._axis_angle()[0]

    @property
    def body_pose(self) -> np.ndarray:
        return self._axis_angle()[1]

    def __len__(self) -> int:
        return int(self.transl.shape[0])

    def sequence(self, k: int) -> SmplSequence:
        return SmplSequence(self.global_orient[k], self.body_pose[k], self.transl[k], self.betas.copy())


@dataclass
class Estimate:
    samples: SmplSamples
    joints: np.ndarray  # (K, F, 24, 3) FK of the samples
    mean: SmplSequence  # F frames: mean translation, chordal-mean rotations (the published point estimate)
    mean_joints: np.ndarray  # (F, 24, 3) FK of `mean` (one batched FK call with the samples')
    joint_std: np.ndarray  # (F, 24): RMS distance of the samples' joints to their mean; shape (0, 24) when K == 1
    latent: np.ndarray  # (K, D) raw VAE latents (same space as encode_motion), D = latent_tokens * latent_dim
    used_interactee: bool
    used_scene: bool
    used_camera: bool = False
    mean_rotations: np.ndarray | None = None  # (F, 24, 3, 3) global joint rotations of `mean` (same FK call)
    engine: str = ""  # "torch" or "onnx"


class _TokenCache:
    """Condition tokens by the content of their input array (exact bytes): a scene or interactee window that did
    not change between windows is not encoded again. Assumes fixed weights (an Estimator is built per evaluation
    during training, see cli/train.py validate_denoiser)."""

    def __init__(self, size: int = 4):
        self.size = size
        self.items: OrderedDict = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, name: str, raw: np.ndarray, compute):
        key = (name, raw.shape, hashlib.blake2b(raw.tobytes(), digest_size=16).digest())
        if key in self.items:
            self.items.move_to_end(key)
            self.hits += 1
            return self.items[key]
        self.misses += 1
        value = compute(raw)
        self.items[key] = value
        if len(self.items) > self.size:
            self.items.popitem(last=False)
        return value


class Estimator:
    """engine: "torch" (eager) or "onnx" (onnxruntime, model/onnx_engine.py; falls back to torch with a warning when
    the export or onnxruntime fails, the reason in `engine_error`). engine_threads: onnxruntime intra-op threads.
    onnx_cache: folder for the exported graphs (default: the user cache, see onnx_engine.cache_root)."""

    def __init__(self, model: SeeMe, metadata: dict | None = None, device="cpu", body_model=None, ckpt_id: str = "",
                 engine: str = "torch", engine_threads: int = 1, onnx_cache=None):  # fmt: skip
        if model.denoiser is None:
            raise ValueError("Estimator needs a model with a denoiser (a 'full' checkpoint)")
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        self.model = model.to(device).eval()
        self.cfg = model.cfg
        self.window_cfg = model.cfg.window
        self.metadata = metadata or {}
        self.device = torch.device(device)
        self.body_model = BuiltinSkeleton() if body_model is None else body_model
        self._builtin = isinstance(self.body_model, BuiltinSkeleton)  # FK in numpy
        self.checkpoint_id = ckpt_id
        self.diffusion = LatentDiffusion(model.cfg.diffusion)
        self.sampler = NumpySampler(model.cfg.diffusion)
        self.consistency = model.cfg.diffusion.sampler == "lcm"
        self.wearer_betas = np.zeros(NUM_BETAS, np.float32)  # used when estimate() gets no betas
        self.latent_size = model.cfg.vae.latent_tokens * model.cfg.vae.latent_dim
        self._latent_mean = model.latent_mean.detach().float().cpu().numpy()
        self._latent_std = float(model.latent_std)
        self.tokens = _TokenCache()
        # where the last estimate's time went (ms): condition tokens, the sampler's loop (the denoiser calls and the
        # numpy step math), the decoder graph, numpy packaging (mean axis-angle, FK, spread), and their total
        self.last_timings_ms: dict[str, float] = {}
        self.engine_error = ""
        self.nets = TorchNets(model, device)
        if engine == "onnx":
            from seeme_ros.model.onnx_engine import EngineUnavailable, OnnxNets

            try:
                self.nets = OnnxNets(model, ckpt_id, engine_threads, onnx_cache, device)
            except EngineUnavailable as e:
                self.engine_error = str(e)
                warnings.warn(f"onnx engine unavailable, using the torch engine: {e}", stacklevel=2)
        self.engine = self.nets.name

    @property
    def sample_steps(self) -> int:
        """The checkpoint's own sampler steps (``diffusion.sample_steps``): what ``steps=None`` or 0 means."""
        return int(self.cfg.diffusion.sample_steps)

    @classmethod
    def from_checkpoint(cls, path=None, device="cpu", body_model=None, engine: str = "torch", engine_threads: int = 1,
                        onnx_cache=None) -> Estimator:  # fmt: skip
        """Load a 'full' checkpoint directory; path=None loads the shipped default checkpoint."""
        d = resolve(path)
        model, meta = load_checkpoint(d, require_denoiser=True, device=device)
        return cls(model, meta, device=device, body_model=body_model, ckpt_id=checkpoint_id(d), engine=engine,
                   engine_threads=engine_threads, onnx_cache=onnx_cache)  # fmt: skip

    # ---- conditions ----------------------------------------------------------------------------------------------
    def _token(self, name: str, raw: np.ndarray) -> np.ndarray:
        return self.tokens.get(name, raw, lambda r: self.nets.condition_token(name, r))

    def _interactee_mu(self, seq: SmplSequence) -> np.ndarray:
        f32 = lambda a: np.ascontiguousarray(a, np.float32)[None]  # noqa: E731
        go, bp, tr = f32(seq.global_orient), f32(seq.body_pose), f32(seq.transl)
        key = np.concatenate([go.ravel(), bp.ravel(), tr.ravel()])
        return self.tokens.get("interactee_motion", key, lambda _: self.nets.encode(go, bp, tr))

    def _conditions(self, win: WindowInputs, use_interactee: bool, use_scene: bool, use_camera: bool = True):
        """(1, C, d) condition tokens of the window (null tokens for absent / ablated conditions), used flags."""
        dcfg = self.cfg.denoiser
        F = self.window_cfg.frames
        raw: dict[str, np.ndarray] = {}
        used = {"interactee": False, "scene": False, "camera": False}
        if dcfg.use_interactee and use_interactee and win.interactee is not None:
            if len(win.interactee) != F:
                raise ValueError(f"window interactee has {len(win.interactee)} frames, the model expects {F}")
            raw["interactee"] = self._interactee_mu(win.interactee)
            used["interactee"] = True
        if dcfg.use_scene and use_scene and win.scene is not None:
            pts = np.asarray(win.scene, np.float32)
            if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
                raise ValueError(f"window scene has shape {pts.shape}, expected (N, 3)")
            raw["scene"] = np.ascontiguousarray(pts[None])
            used["scene"] = True
        if self.window_cfg.use_camera_trajectory and use_camera and win.camera is not None:
            cam = np.asarray(win.camera, np.float32)
            if cam.shape != (F, 9):
                raise ValueError(f"window camera has shape {cam.shape}, expected ({F}, 9)")
            raw["camera"] = np.ascontiguousarray(cam[None])
            used["camera"] = True
        toks = [self._token(c, raw[c]) if c in raw else self.nets.null_token(c) for c in self.model.denoiser.conditions]
        d = self.cfg.denoiser.d_model
        tokens = np.concatenate(toks, axis=1) if toks else np.zeros((1, 0, d), np.float32)
        return tokens, used

    def _unconditional(self) -> np.ndarray:
        toks = [self.nets.null_token(c) for c in self.model.denoiser.conditions]
        return np.concatenate(toks, axis=1) if toks else np.zeros((1, 0, self.cfg.denoiser.d_model), np.float32)

    # ---- inference -----------------------------------------------------------------------------------------------
    def estimate(
        self,
        win: WindowInputs,
        num_samples: int = 1,
        steps: int | None = None,
        guidance: float = 1.0,
        seed: int = 0,
        warm_start: np.ndarray | None = None,
        warm_strength: float = 0.5,
        use_interactee: bool = True,
        use_scene: bool = True,
        use_camera: bool = True,
        betas: np.ndarray | None = None,
    ) -> Estimate:
        """Sample `num_samples` wearer motions for one window in one batch (deterministic for a given seed).

        steps: sampling steps (None or 0, the default: the checkpoint's `diffusion.sample_steps`).
        guidance: the guidance scale (1.0 = off); for a DDIM checkpoint classifier-free guidance (> 1 doubles the
        denoiser batch), for a distilled consistency checkpoint (`diffusion.sampler: lcm`) an input of the network (no
        second batch). warm_start: a (D,) raw latent (e.g. `encode_motion` of the previous estimate moved into this
        window) to start from at strength `warm_strength` (SDEdit). use_interactee / use_scene / use_camera = False
        ablate a condition (null token; the camera only matters for models trained with it). betas: the wearer's
        shape for FK (default `self.wearer_betas`)."""
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        steps = int(steps or self.cfg.diffusion.sample_steps)
        K, L, Dz = num_samples, self.cfg.vae.latent_tokens, self.cfg.vae.latent_dim
        t0 = time.perf_counter()
        tokens, used = self._conditions(win, use_interactee, use_scene, use_camera)
        t1 = time.perf_counter()
        nets = self.nets
        cond = np.repeat(tokens, K, axis=0)
        if self.consistency or guidance == 1.0:
            w = np.full(K, guidance, np.float32) if nets.guided_input else None

            def denoise(x, t):
                return nets.denoise(x, np.full(K, t, np.int64), cond, w)

        else:
            uncond = self._unconditional()
            both = np.concatenate([cond, np.repeat(uncond, K, axis=0)], axis=0)
            w2 = np.full(2 * K, guidance, np.float32) if nets.guided_input else None

            def denoise(x, t):
                e = nets.denoise(np.concatenate([x, x], 0), np.full(2 * K, t, np.int64), both, w2)
                e_c, e_u = e[:K], e[K:]
                return e_u + guidance * (e_c - e_u)

        gen = torch.Generator().manual_seed(int(seed))
        noise = torch.randn((K, L, Dz), generator=gen).numpy()
        warm = None
        if warm_start is not None:
            w0 = np.asarray(warm_start, np.float32)
            if w0.size != L * Dz:
                raise ValueError(f"warm_start has {w0.size} values, the latent has {L * Dz}")
            warm = (w0.reshape(1, L, Dz) - self._latent_mean) / self._latent_std
        t2 = time.perf_counter()
        z = self.sampler.run(denoise, noise, steps, warm_start=warm, strength=warm_strength, generator=gen)
        t3 = time.perf_counter()
        latent = z * self._latent_std + self._latent_mean
        decoded = nets.decode(z)
        t4 = time.perf_counter()
        est = self._package(*decoded, latent, used, betas)
        t5 = time.perf_counter()
        self.last_timings_ms = {"conditions": (t1 - t0) * 1e3, "sampling": (t3 - t2) * 1e3,
                                "decode": (t4 - t3) * 1e3, "package": (t5 - t4) * 1e3, "total": (t5 - t0) * 1e3}
        return est

    def _package(self, rot, tr, mean_rot, latent: np.ndarray, used: dict, betas) -> Estimate:
        """The decoder's outputs (engine.DecodeGraph): rot (K, F, 24, 3, 3) local rotations of the samples, tr (K, F,
        3), mean_rot (F, 24, 3, 3) their chordal mean -> an Estimate, with FK of the K samples and the mean in one
        batched call (numpy for the built-in skeleton, else the body model's). A mean rotation where the graph's polar
        iteration did not converge (samples spread over more than ~90 degrees) is projected by SVD instead."""
        K = rot.shape[0]
        b = np.asarray(self.wearer_betas if betas is None else betas, np.float32).reshape(NUM_BETAS)
        bad = unconverged(mean_rot)
        if bad.any():
            mean_rot = mean_rot.copy()
            mean_rot[bad] = nearest_rotation(rot.mean(0)[bad])
        rot_all = np.concatenate([rot, mean_rot[None]], 0)
        tr_all = np.concatenate([tr, tr.mean(0, keepdims=True)], 0).astype(np.float32)
        mean_aa = np_mat_to_aa(mean_rot)
        if self._builtin:
            joints, grots = fk_numpy(rot_all, tr_all, self.body_model.rest_joints_np(b))
        else:
            aa_all = np_mat_to_aa(rot_all)
            with torch.no_grad():
                j, r = self.body_model.forward(torch.from_numpy(aa_all[:, :, 0]), torch.from_numpy(aa_all[:, :, 1:]),
                                               torch.from_numpy(tr_all), torch.from_numpy(b))  # fmt: skip
            joints, grots = j.float().numpy(), r.float().numpy()
        sj = joints[:K]
        if K > 1:
            std = np.sqrt(((sj - sj.mean(0)) ** 2).sum(-1).mean(0)).astype(np.float32)
        else:
            std = np.zeros((0, 24), np.float32)
        return Estimate(
            samples=SmplSamples.from_rotmats(rot, tr, b.copy()),
            joints=sj,
            mean=SmplSequence(mean_aa[:, 0].copy(), mean_aa[:, 1:].copy(), tr_all[K].copy(), b.copy()),
            mean_joints=joints[K],
            joint_std=std,
            latent=latent.reshape(K, -1).astype(np.float32),
            used_interactee=used["interactee"],
            used_scene=used["scene"],
            used_camera=used["camera"],
            mean_rotations=grots[K],
            engine=self.engine,
        )

    def encode_motion(self, seq_canonical: SmplSequence) -> np.ndarray:
        """Posterior-mean VAE latent (D,) of an F-frame canonical motion (for warm starts between windows)."""
        F = self.window_cfg.frames
        if len(seq_canonical) != F:
            raise ValueError(f"encode_motion: {len(seq_canonical)} frames, the model expects {F}")
        f32 = lambda a: np.ascontiguousarray(a, np.float32)[None]  # noqa: E731
        mu = self.nets.encode(f32(seq_canonical.global_orient), f32(seq_canonical.body_pose), f32(seq_canonical.transl))
        return mu.reshape(-1).astype(np.float32)
