"""The one settings schema of the live estimator: the node's parameters, the stream's settings, and the sampling
defaults of `seeme-eval` and the demo all come from here.

Each field of ``LiveSettings`` carries, in its metadata, a description, its range or choices, and whether it may
change while the estimator runs. The defaults are written once, in ``config/seeme_node.yaml`` (one ``/**:`` section
that any node name matches); this module reads that file when it is imported and refuses a file whose keys differ
from the schema. Derived from the schema:

- ``seeme_ros.ros.params``: the node's parameter declarations (ParameterDescriptor with ranges) and their validation;
- ``seeme_ros.cli.eval``: the sampling options (``--num-samples``, ``--num-inference-steps`` ...), with these defaults;
- the demo's ``-p NAME=VALUE`` overrides (``overrides()``).

No ROS here. ``num_inference_steps: 0`` means the checkpoint's own ``diffusion.sample_steps``; ``window_frames``,
``scene_points`` and ``scene_crop_radius`` of 0 likewise take the checkpoint's value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import yaml

from seeme_ros.config import ConfigError, find_config, load_dataclass

SETTINGS_FILE = "seeme_node"  # config/seeme_node.yaml
SECTION = "/**"
BETWEEN_FRAMES = ("latest", "window")
DEVICES = ("cpu", "cuda", "auto")
ENGINES = ("onnx", "torch")
POSE_SOURCES = ("topic", "tf", "odometry")


def _load_defaults() -> dict:
    path = find_config(SETTINGS_FILE)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        values = data[SECTION]["ros__parameters"]
    except (yaml.YAMLError, TypeError, KeyError) as exc:
        raise ConfigError(f"{path}: expected '{SECTION}: ros__parameters: {{...}}' ({type(exc).__name__}: {exc})") \
            from None
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: '{SECTION}: ros__parameters' must be a mapping")
    return values


_DEFAULTS = _load_defaults()


def _spec(name: str, description: str, runtime: bool, *, int_range=None, float_range=None, choices=None,
          check=None, scope: str = "stream"):  # fmt: skip
    """A settings field whose default is config/seeme_node.yaml's value for ``name`` (the one place it is written)."""
    if name not in _DEFAULTS:
        raise ConfigError(f"{find_config(SETTINGS_FILE)}: parameter {name!r} is missing")
    return field(default=_DEFAULTS[name], metadata=dict(description=description, runtime=runtime,
                 int_range=int_range, float_range=float_range, choices=choices, check=check, scope=scope))  # fmt: skip


def _frame_name(v: str) -> str | None:
    if not v or v.startswith("/") or any(c.isspace() for c in v):
        return "must be a non-empty frame name without a leading '/' or spaces"
    return None


def _world_frame(v: str) -> str | None:
    return None if v == "" else _frame_name(v)


def _checkpoint_dir(v: str) -> str | None:
    from seeme_ros.model.checkpoint import resolve, shipped

    if resolve(v).is_dir():
        return None
    return f"checkpoint {v!r} is neither a directory nor a shipped checkpoint ({', '.join(shipped())})"


@dataclass
class LiveSettings:
    """Settings of the live estimator (node parameters). ``scope`` "node" fields are read by the node only."""

    checkpoint: str = _spec(
        "checkpoint",
        "Checkpoint: a directory, or the name of a shipped one (seeme_ros/checkpoints/<name>: default_lcm, default, "
        "camera, ...); empty = checkpoints/default.",
        False,
        check=_checkpoint_dir,
        scope="node",
    )
    device: str = _spec(
        "device", "Torch device: cpu, cuda or auto (cuda when available).", False, choices=DEVICES, scope="node"
    )
    engine: str = _spec(
        "engine",
        "Inference engine: onnx (onnxruntime, graphs exported from the checkpoint once and cached in the user cache "
        "folder; releases the GIL for each network call) or torch (eager PyTorch). onnx falls back to torch with a "
        "warning when the export fails.",
        False,
        choices=ENGINES,
        scope="node",
    )
    engine_threads: int = _spec(
        "engine_threads",
        "Intra-op threads of the onnx engine (1 leaves the other core to the executor on 2 cores).",
        False,
        int_range=(1, 64),
        scope="node",
    )
    window_frames: int = _spec(
        "window_frames",
        "Frames per window; 0 = the checkpoint's (any other value must equal it).",
        False,
        int_range=(0, 1000),
    )
    stride: int = _spec(
        "stride",
        "A new window every this many headset frames (frames in between: see between_frames).",
        False,
        int_range=(1, 1000),
    )
    between_frames: str = _spec(
        "between_frames",
        "Frames that start no window (between strides, or whose window was superseded): 'latest' = published at "
        "arrival from the latest completed window (its last pose held, translation extrapolated at its last velocity "
        "for at most stride + 2 frames, no FK); 'window' = published by the next window that covers them (later, "
        "from a window that saw them). Both publish every stamp exactly once and in stamp order ('latest' also "
        "publishes a frame whose window still runs when a later frame arrives).",
        True,
        choices=BETWEEN_FRAMES,
    )
    num_samples: int = _spec(
        "num_samples",
        "Diffusion samples per window (K); the estimate is their mean, joint_std their spread.",
        True,
        int_range=(1, 64),
    )
    num_inference_steps: int = _spec(
        "num_inference_steps",
        "Sampler steps per window; 0 = the checkpoint's own (diffusion.sample_steps).",
        True,
        int_range=(0, 1000),
    )
    guidance_scale: float = _spec(
        "guidance_scale",
        "Classifier-free guidance scale (1.0 = off, > 1 doubles the denoiser batch).",
        True,
        float_range=(0.0, 20.0),
    )
    seed: int = _spec("seed", "Random seed of the sampler and the scene subsampling.", True, int_range=(0, 2**31 - 1))
    use_scene: bool = _spec("use_scene", "Condition on /scene/points when a cloud is available.", True)
    use_interactee: bool = _spec(
        "use_interactee", "Condition on /interactee/body when a fresh body is available.", True
    )
    use_camera: bool = _spec(
        "use_camera",
        "Condition on the headset trajectory (/headset/pose over the window), for checkpoints trained with it.",
        True,
    )
    scene_points: int = _spec(
        "scene_points", "Scene points per window; 0 = the checkpoint's.", False, int_range=(0, 1_000_000)
    )
    scene_crop_radius: float = _spec(
        "scene_crop_radius",
        "Horizontal crop radius around the people (m); 0 = the checkpoint's.",
        False,
        float_range=(0.0, 100.0),
    )
    scene_downsample_points: int = _spec(
        "scene_downsample_points",
        "A cloud with more points is voxel-downsampled to at most this many once, when it arrives.",
        False,
        int_range=(1000, 10_000_000),
    )
    interactee_timeout: float = _spec(
        "interactee_timeout",
        "Longest interactee gap bridged (s); older means missing / stale.",
        True,
        float_range=(0.001, 60.0),
    )
    pose_timeout: float = _spec(
        "pose_timeout",
        "A headset pose older than this (s) at a window's last frame marks the pose stale.",
        True,
        float_range=(0.001, 60.0),
    )
    clock_timeout: float = _spec(
        "clock_timeout",
        "Without a headset image for this long (s) the node steps on interactee stamps.",
        True,
        float_range=(0.01, 3600.0),
        scope="node",
    )
    history: float = _spec(
        "history", "How long pose and interactee samples are kept (s).", False, float_range=(1.0, 3600.0)
    )
    world_frame: str = _spec(
        "world_frame",
        "Frame of the outputs, and of the headset pose, interactee and scene inputs. Empty = adopt the frame of the "
        "first headset pose (e.g. 'map'; said once in the log and in /diagnostics). Inputs in another frame are "
        "moved through TF (/tf, /tf_static) when a transform is available, else rejected.",
        False,
        check=_world_frame,
        scope="node",
    )
    headset_pose_source: str = _spec(
        "headset_pose_source",
        "Where the headset pose comes from: 'topic' = geometry_msgs/PoseStamped on /headset/pose; 'tf' = the "
        "transform world_frame -> camera_frame on /tf (world_frame empty: the root of camera_frame's TF tree); "
        "'odometry' = nav_msgs/Odometry on /headset/odom (its child_frame_id is camera_frame, or is joined to it "
        "through TF).",
        False,
        choices=POSE_SOURCES,
        scope="node",
    )
    camera_frame: str = _spec(
        "camera_frame",
        "Frame of the headset body (REP 103, x forward); inputs in this frame (or its "
        "'<camera_frame>_optical' frame) are moved into the world with the headset pose.",
        False,
        check=_frame_name,
        scope="node",
    )
    latency_budget: float = _spec(
        "latency_budget",
        "Window time budget (s): when windows take longer than this (or than the time between two windows) the "
        "sampling steps down (K, then steps, then stride) and back up when there is headroom; 0 = never.",
        True,
        float_range=(0.0, 10.0),
    )
    frame_deadline: float = _spec(
        "frame_deadline",
        "With between_frames 'latest': a window's trigger frame that its window has not published this long (s) "
        "after the frame arrived is published from the latest window, as the frames between windows are (bounds the "
        "latency tail; the late window still publishes its other frames); 0 = it waits for its window or the next "
        "frame.",
        True,
        float_range=(0.0, 10.0),
    )
    stamp_tolerance: float = _spec(
        "stamp_tolerance",
        "A headset frame whose stamp goes backwards, or forward by more than the wall time since the previous frame "
        "plus this (s), is an outlier: rejected and counted, the window is kept.",
        True,
        float_range=(0.001, 3600.0),
    )
    new_timeline_frames: int = _spec(
        "new_timeline_frames",
        "This many consecutive outlier frames that agree with each other are a new timeline (a looping bag: the "
        "window restarts with them; a forward jump: they join the window), not outliers.",
        True,
        int_range=(1, 1000),
    )
    flush_timeout: float = _spec(
        "flush_timeout",
        "After this long (s) without a headset frame, the frames not yet estimated get a window ending at the last "
        "frame (padded at its start by holding the first frame when fewer than window_frames came).",
        True,
        float_range=(0.01, 3600.0),
        scope="node",
    )
    scene_min_interval: float = _spec(
        "scene_min_interval",
        "A re-published scene cloud is prepared (parsed, voxel-downsampled) on its own thread at most once per this "
        "many seconds (the newest waiting cloud wins); an unchanged cloud is not prepared again.",
        True,
        float_range=(0.0, 3600.0),
        scope="node",
    )
    publish_samples: bool = _spec("publish_samples", "Put the K diffusion samples into every WearerEstimate.", True)
    warm_strength: float = _spec(
        "warm_strength",
        "Warm start from the previous window (0 = off; measured: 0.5 cost +48 mm MPJPE "
        "with the shipped checkpoint; blend_frames alone removes most of the seam jitter).",
        True,
        float_range=(0.0, 1.0),
    )
    head_anchor: bool = _spec(
        "head_anchor",
        "Shift each frame's estimated body so that its head joint sits where the headset pose puts the wearer's head "
        "(the headset is worn: head = headset position minus the eye offset, headset_eye_forward / headset_eye_up, "
        "in the head's frame); only while the headset is tracked. false = the model's own translation (the paper's).",
        True,
    )
    headset_eye_forward: float = _spec(
        "headset_eye_forward",
        "Headset origin ahead of the SMPL head joint (m, along the head's forward axis), for head_anchor.",
        True,
        float_range=(-0.5, 0.5),
    )
    headset_eye_up: float = _spec(
        "headset_eye_up",
        "Headset origin above the SMPL head joint (m, along the head's up axis), for head_anchor.",
        True,
        float_range=(-0.5, 0.5),
    )
    blend_frames: int = _spec(
        "blend_frames",
        "Frames over which a window boundary offset is blended out (0 = off).",
        True,
        int_range=(0, 1000),
    )
    max_scene_points: int = _spec(
        "max_scene_points", "Clouds with more points are rejected.", True, int_range=(1, 100_000_000), scope="node"
    )
    marker_lifetime: float = _spec(
        "marker_lifetime", "Lifetime of /wearer/markers (s).", True, float_range=(0.0, 3600.0), scope="node"
    )
    torch_threads: int = _spec(
        "torch_threads",
        "torch.set_num_threads for the estimator (process-wide); 0 = torch's default (one per "
        "core). 1 leaves the other cores to the executor: on 2 cores torch's default makes "
        "windows several times slower.",
        False,
        int_range=(0, 256),
        scope="node",
    )

    def __post_init__(self) -> None:
        reasons = [r for f in dataclasses.fields(self) if (r := validate_value(f.name, getattr(self, f.name)))]
        if reasons:
            raise ValueError("; ".join(reasons))
        if self.window_frames and self.stride > self.window_frames:
            raise ValueError(f"stride ({self.stride}) must not exceed window_frames ({self.window_frames})")
        for f in dataclasses.fields(self):  # an integer where a float is declared is simply a float
            if f.type in ("float", float):
                setattr(self, f.name, float(getattr(self, f.name)))

    def replace(self, **changes) -> LiveSettings:
        return dataclasses.replace(self, **changes)


_FIELDS = {f.name: f for f in dataclasses.fields(LiveSettings)}
_TYPES = {"bool": bool, "int": int, "float": float, "str": str}


if unknown := sorted(set(_DEFAULTS) - set(_FIELDS)):
    raise ConfigError(f"{find_config(SETTINGS_FILE)}: unknown parameter(s) {unknown}; known: {', '.join(_FIELDS)}")


def field_type(name: str) -> type:
    return _TYPES[str(_FIELDS[name].type)] if isinstance(_FIELDS[name].type, str) else _FIELDS[name].type


def spec(name: str) -> dict:
    """Metadata of one setting: description, runtime, int_range, float_range, choices, check, scope."""
    if name not in _FIELDS:
        raise KeyError(f"unknown setting {name!r} (known: {', '.join(_FIELDS)})")
    return dict(_FIELDS[name].metadata)


def names(scope: str | None = None) -> list[str]:
    return [n for n, f in _FIELDS.items() if scope is None or f.metadata["scope"] == scope]


def default(name: str):
    return _DEFAULTS[name]


def defaults() -> LiveSettings:
    return LiveSettings()


def validate_value(name: str, value) -> str | None:
    """Why ``value`` is not valid for setting ``name``, or None. An integer is accepted for a float."""
    if name not in _FIELDS:
        return f"unknown setting {name!r}"
    meta = _FIELDS[name].metadata
    expected = field_type(name)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, expected) or (expected in (int, float) and isinstance(value, bool)):
        return f"{name} must be {_type_word(expected)}, got {value!r} ({type(value).__name__})"
    lo_hi = meta["int_range"] or meta["float_range"]
    if lo_hi is not None and not (math.isfinite(value) and lo_hi[0] <= value <= lo_hi[1]):
        return f"{name} must be in [{lo_hi[0]}, {lo_hi[1]}], got {value}"
    if meta["choices"] is not None and value not in meta["choices"]:
        return f"{name} must be one of {', '.join(map(repr, meta['choices']))}, got {value!r}"
    if meta["check"] is not None and (reason := meta["check"](value)):
        return f"{name} {reason}"
    return None


def _type_word(tp: type) -> str:
    return {bool: "a boolean (true/false)", int: "an integer", float: "a number", str: "a string"}[tp]


def overrides(base: LiveSettings, values: dict) -> LiveSettings:
    """``base`` with ``values`` applied; unknown names and invalid values raise ValueError naming the setting."""
    for name, value in values.items():
        reason = validate_value(name, value)
        if reason:
            raise ValueError(reason)
    return base.replace(**values)


def from_mapping(mapping: dict, where: str = "settings") -> LiveSettings:
    """LiveSettings from a (partial) mapping, e.g. a params file's ``ros__parameters``; one-line ConfigError on a bad
    key or value."""
    full = dict(_DEFAULTS)
    for name, value in mapping.items():
        reason = validate_value(name, value)
        if reason:
            raise ConfigError(f"{where}: {reason}")
        full[name] = value
    return load_dataclass(LiveSettings, full, where)


def markdown_table() -> str:
    """The settings as a Markdown table (name, default, changeable while running, range or choices, meaning): the
    README's parameter table is this output (``python -m seeme_ros.live.settings``)."""
    rows = ["| parameter | default | changeable while running | range | meaning |", "|---|---|---|---|---|"]
    for name in names():
        meta = spec(name)
        lo_hi = meta["int_range"] or meta["float_range"]
        rng = f"{lo_hi[0]} .. {lo_hi[1]}" if lo_hi else (" \\| ".join(meta["choices"]) if meta["choices"] else "")
        value = default(name)
        shown = "''" if value == "" else str(value)
        rows.append(f"| `{name}` | {shown} | {'yes' if meta['runtime'] else 'no'} | {rng} | {meta['description']} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
