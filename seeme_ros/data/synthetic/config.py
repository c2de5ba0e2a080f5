"""The synthetic generator's settings (``SyntheticConfig`` and its parts, values in config/data/synthetic.yaml),
the scenario and split names, and the disjoint seed ranges of the train / val / test splits (``split_seeds``)."""

from __future__ import annotations

from dataclasses import dataclass

SCENARIOS = ("approach", "conversation", "side_by_side", "sitting", "handover")
SPLITS = ("train", "val", "test")


@dataclass
class ScenarioWeights:
    """Relative weights of the scenario families (drawn per episode)."""

    approach: float
    conversation: float
    side_by_side: float
    sitting: float
    handover: float


@dataclass
class SplitRanges:
    """Disjoint seed ranges: split ``s`` uses seeds ``[start, start + size)``."""

    train_start: int
    val_start: int
    test_start: int
    size: int


@dataclass
class InteracteeNoise:
    """EgoHMR-style estimation noise on the interactee (``noisy_interactee``)."""

    orient_sigma_deg: float  # global_orient, per frame
    pose_sigma_deg: float  # each body_pose joint, per frame
    correlation_frames: float  # temporal smoothing of the noise (Gaussian sigma, frames); 0 = white
    transl_sigma_m: float  # translation noise at zero distance
    transl_sigma_per_m: float  # growth with the distance to the camera
    depth_factor: float  # extra noise along the viewing ray (monocular depth is the weak direction)
    betas_sigma: float
    dropout_rate_hz: float  # tracking dropouts per second
    dropout_frames: tuple[int, int]
    fov_deg: float  # horizontal field of view; the interactee's pelvis outside it is invalid (0 = off)


@dataclass
class SyntheticConfig:
    """Generator settings, loaded from config/data/synthetic.yaml (``from_yaml``); the values live there only."""

    fps: float
    episode_seconds: float
    scene_points: int
    scene_noise_m: float
    furniture_point_weight: float  # furniture surfaces get this many times more points per m^2
    camera_jitter_pos_m: float  # headset tracking jitter (0 = exact head pose)
    camera_jitter_rot_deg: float
    height_range: tuple[float, float]
    speed_range: tuple[float, float]
    conversation_distance: tuple[float, float]  # pelvis to pelvis, standing
    handover_distance: tuple[float, float]
    side_by_side_distance: tuple[float, float]
    room_size: tuple[float, float]
    wall_height: tuple[float, float]
    floor_height: tuple[float, float]  # world z of the floor
    world_offset_m: float  # room corner placed uniformly in [-x, x]^2
    two_phase_prob: float  # probability that a scenario gets its optional second phase
    scenarios: ScenarioWeights
    splits: SplitRanges
    noise: InteracteeNoise

    @property
    def num_frames(self) -> int:
        return int(round(self.episode_seconds * self.fps))

    @classmethod
    def from_yaml(cls, path: str = "data/synthetic") -> SyntheticConfig:
        """Load a YAML file (a path or a config name resolved by ``seeme_ros.config.find_config``)."""
        from seeme_ros.config import load_dataclass, load_yaml

        return load_dataclass(cls, load_yaml(path), "synthetic")


_DEFAULT_CFG: SyntheticConfig | None = None


def default_config() -> SyntheticConfig:
    """config/data/synthetic.yaml, loaded once per process."""
    global _DEFAULT_CFG
    if _DEFAULT_CFG is None:
        _DEFAULT_CFG = SyntheticConfig.from_yaml()
    return _DEFAULT_CFG


def split_seeds(split: str, n: int, cfg: SyntheticConfig | None = None) -> list[int]:
    """The first ``n`` seeds of ``split`` ("train", "val", "test"); the splits' seed ranges are disjoint."""
    cfg = default_config() if cfg is None else cfg
    r = cfg.splits
    starts = {"train": r.train_start, "val": r.val_start, "test": r.test_start}
    if split not in starts:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    bounds = sorted((v, k) for k, v in starts.items())
    for (a, ka), (b, kb) in zip(bounds, bounds[1:], strict=False):
        if a + r.size > b:
            raise ValueError(f"seed ranges of {ka!r} and {kb!r} overlap (size {r.size})")
    if not 0 <= n <= r.size:
        raise ValueError(f"split {split!r} has {r.size} seeds; asked for {n}")
    return list(range(starts[split], starts[split] + n))
