"""The onnxruntime engine: the graphs of model/engine.py exported with `torch.onnx.export` and run by onnxruntime.

Why: the model is small (about 1 M parameters over a handful of tokens), so eager PyTorch spends a window in Python
between ops, holding the GIL the node's executor needs. `InferenceSession.run` does a whole graph in C++ and releases
the GIL for the call.

The ONNX files are derived from the loaded checkpoint and cached (never pickled) under
`$XDG_CACHE_HOME/seeme_ros/onnx/<checkpoint id>-e<EXPORT_VERSION>/` (default `~/.cache/...`), one file per graph and a
`manifest.json` holding the fingerprint of what they were exported from (config, every weight and statistic, the export
version); a mismatch or an unreadable file re-exports. Files are written to a temporary name and renamed, so concurrent
processes never see a half-written one. Export (TorchScript exporter, `dynamo=False`, opset 17) has dynamic batch
sizes (K, 2K under classifier-free guidance) and scene point counts. Anything that fails raises `EngineUnavailable`;
the estimator then falls back to the torch engine with a warning.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from pathlib import Path

import numpy as np
import torch

from seeme_ros.config import to_dict
from seeme_ros.model import SeeMe
from seeme_ros.model.engine import DecodeGraph, DenoiseGraph, EncodeGraph, condition_graph, null_tokens

EXPORT_VERSION = 3  # 3: the decoder graph returns the mean rotations, not the axis-angle
OPSET = 17
MANIFEST = "manifest.json"


class EngineUnavailable(RuntimeError):
    """The onnxruntime engine cannot run this checkpoint here (missing package, export or load failure)."""


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "seeme_ros" / "onnx"


def fingerprint(model: SeeMe) -> str:
    """SHA-256 of the model config, every tensor of the state dict (weights and statistics) and the export version."""
    h = hashlib.sha256(f"export-v{EXPORT_VERSION}".encode())
    h.update(json.dumps(to_dict(model.cfg), sort_keys=True).encode())
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _graphs(model: SeeMe) -> dict[str, tuple]:
    """name -> (module, example inputs, input names, output names, dynamic axes)."""
    cfg = model.cfg
    F, L, Dz = cfg.window.frames, cfg.vae.latent_tokens, cfg.vae.latent_dim
    den = model.denoiser
    d = den.cfg.d_model
    C = sum({"interactee": L}.get(c, 1) for c in den.conditions)
    B = 2
    batch = {0: "batch"}
    g: dict[str, tuple] = {
        "encode": (
            EncodeGraph(model),
            (torch.zeros(B, F, 3), torch.zeros(B, F, 23, 3), torch.zeros(B, F, 3)),
            ["global_orient", "body_pose", "transl"],
            ["mu"],
            {"global_orient": batch, "body_pose": batch, "transl": batch, "mu": batch},
        ),
        "decode": (
            DecodeGraph(model),
            (torch.randn(B, L, Dz),),
            ["z"],
            ["rotmats", "transl", "mean_rotmats"],
            {"z": batch, "rotmats": batch, "transl": batch},
        ),
    }
    names = ["z_t", "t", "cond"]
    example = [torch.randn(B, L, Dz), torch.full((B,), 500, dtype=torch.int64), torch.randn(B, C, d)]
    if cfg.denoiser.guidance_embedding:
        names.append("guidance")
        example.append(torch.full((B,), 2.0))
    g["denoise"] = (DenoiseGraph(model), tuple(example), names, ["eps"], {n: batch for n in [*names, "eps"]})
    if "interactee" in den.conditions:
        g["interactee"] = (condition_graph(model, "interactee"), (torch.randn(1, L, Dz),), ["mu"], ["tokens"],
                           {"mu": batch, "tokens": batch})  # fmt: skip
    if "scene" in den.conditions:
        g["scene"] = (condition_graph(model, "scene"), (torch.randn(1, cfg.window.scene_points, 3),), ["points"],
                      ["tokens"], {"points": {0: "batch", 1: "points"}, "tokens": batch})  # fmt: skip
    if "camera" in den.conditions:
        g["camera"] = (condition_graph(model, "camera"), (torch.randn(1, F, 9),), ["camera"], ["tokens"],
                       {"camera": batch, "tokens": batch})  # fmt: skip
    return g


def _export(module, example, in_names, out_names, axes, path: Path) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    # a fresh wrapper is in training mode, and export restores the mode it found on every submodule: put it in eval
    # mode first, or the shared model would come back with dropout on
    module.eval()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # TracerWarnings on the shape checks of the eager code
            torch.onnx.export(
                module,
                example,
                str(tmp),
                input_names=in_names,
                output_names=out_names,
                dynamic_axes=axes,
                opset_version=OPSET,
                dynamo=False,
                do_constant_folding=True,
            )
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name) or "checkpoint"


class OnnxNets:
    """The engine.TorchNets functions on onnxruntime sessions. `threads`: intra-op threads per session (1: a window's
    tensors are small, more threads only contend on a 2-core machine). `device` "cuda" uses the CUDA execution
    provider when onnxruntime has it."""

    name = "onnx"

    def __init__(self, model: SeeMe, checkpoint_id: str = "", threads: int = 1, cache_dir=None, device="cpu"):
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise EngineUnavailable(f"onnxruntime is not installed ({e})") from e
        if model.denoiser is None:
            raise EngineUnavailable("the model has no denoiser")
        if threads < 1:
            raise ValueError(f"engine threads must be >= 1, got {threads}")
        self.ort = ort
        self.threads = int(threads)
        self.guided_input = model.cfg.denoiser.guidance_embedding
        fp = fingerprint(model)
        ident = checkpoint_id or f"model-{fp[:12]}"
        self.dir = Path(cache_dir) if cache_dir is not None else cache_root() / f"{_safe(ident)}-e{EXPORT_VERSION}"
        providers = ["CPUExecutionProvider"]
        if str(device).startswith("cuda"):
            if "CUDAExecutionProvider" in ort.get_available_providers():
                providers = ["CUDAExecutionProvider", "CPUExecutionProvider"]
            else:
                warnings.warn("onnx engine: this onnxruntime has no CUDA execution provider; running on the CPU",
                              stacklevel=3)  # fmt: skip
        self.providers = providers
        self._null = null_tokens(model)
        if any(p.device.type != "cpu" for p in model.parameters()):
            import copy

            model = copy.deepcopy(model).cpu().eval()  # the exporter traces on the CPU; the estimator keeps its model
        graphs = _graphs(model)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            fresh = self._manifest_matches(fp, graphs)
            self.sessions = {}
            for name, spec in graphs.items():
                path = self.dir / f"{name}.onnx"
                self.sessions[name] = self._session(path, spec, reuse=fresh)
            if not fresh:
                tmp = self.dir / f"{MANIFEST}.{os.getpid()}.tmp"
                info = {"fingerprint": fp, "graphs": sorted(graphs), "checkpoint_id": ident,
                        "export_version": EXPORT_VERSION, "opset": OPSET, "torch": torch.__version__,
                        "onnxruntime": ort.__version__}  # fmt: skip
                tmp.write_text(json.dumps(info, indent=2))
                os.replace(tmp, self.dir / MANIFEST)
        except EngineUnavailable:
            raise
        except Exception as e:  # noqa: BLE001 - any exporter / runtime / file-system error means: no onnx engine
            raise EngineUnavailable(f"ONNX export or load failed in {self.dir}: {type(e).__name__}: {e}") from e
        self._inputs = {n: [i.name for i in s.get_inputs()] for n, s in self.sessions.items()}

    def _manifest_matches(self, fp: str, graphs: dict) -> bool:
        try:
            m = json.loads((self.dir / MANIFEST).read_text())
        except (OSError, ValueError):
            return False
        return m.get("fingerprint") == fp and m.get("graphs") == sorted(graphs)

    def _options(self):
        so = self.ort.SessionOptions()
        so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        so.execution_mode = self.ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = self.ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-waiting on a shared CPU
        so.log_severity_level = 3
        return so

    def _session(self, path: Path, spec, reuse: bool):
        if reuse and path.is_file():
            try:
                return self.ort.InferenceSession(str(path), self._options(), providers=self.providers)
            except Exception:  # noqa: BLE001 - a damaged cache file: export it again
                pass
        _export(*spec, path)
        return self.ort.InferenceSession(str(path), self._options(), providers=self.providers)

    def _run(self, name: str, *arrays) -> list[np.ndarray]:
        feed = dict(zip(self._inputs[name], arrays, strict=True))
        return self.sessions[name].run(None, feed)

    # ---- the engine functions (numpy in, numpy out) ---------------------------------------------------------------
    def encode(self, global_orient, body_pose, transl) -> np.ndarray:
        f = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
        return self._run("encode", f(global_orient), f(body_pose), f(transl))[0]

    def condition_token(self, name: str, raw: np.ndarray) -> np.ndarray:
        return self._run(name, np.ascontiguousarray(raw, np.float32))[0]

    def null_token(self, name: str) -> np.ndarray:
        return self._null[name]

    def denoise(self, z, t, cond, guidance=None) -> np.ndarray:
        args = [np.ascontiguousarray(z, np.float32), np.ascontiguousarray(t, np.int64),
                np.ascontiguousarray(cond, np.float32)]  # fmt: skip
        if self.guided_input:
            args.append(np.ascontiguousarray(guidance, np.float32))
        return self._run("denoise", *args)[0]

    def decode(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(self._run("decode", np.ascontiguousarray(z, np.float32)))
