"""SMPL parameter sequence for one person (numpy, the type at module boundaries)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

NUM_BODY_JOINTS = 23
NUM_BETAS = 10


def _f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


@dataclass
class SmplSequence:
    """T frames of SMPL parameters in one frame of reference (see docs/architecture.md).

    global_orient (T, 3) and body_pose (T, 23, 3) are axis-angle (radians), transl (T, 3) metres, betas (10,).
    Arrays are converted to float32 on construction; no other checking happens until ``validate()``.
    """

    global_orient: np.ndarray
    body_pose: np.ndarray
    transl: np.ndarray
    betas: np.ndarray = field(default_factory=lambda: np.zeros(NUM_BETAS, np.float32))
    gender: str = "neutral"
    model: str = "smpl"

    def __post_init__(self) -> None:
        self.global_orient = _f32(self.global_orient)
        self.body_pose = _f32(self.body_pose)
        self.transl = _f32(self.transl)
        self.betas = _f32(self.betas)

    def __len__(self) -> int:
        return int(self.global_orient.shape[0])

    def __getitem__(self, index) -> SmplSequence:
        """Frame range (``seq[a:b]``, with step), a single frame kept as a length-1 sequence (``seq[i]``), or the
        frames picked by an integer index array or a boolean mask (``seq[np.flatnonzero(valid)]``, ``seq[valid]``)."""
        if isinstance(index, (int, np.integer)):
            n = len(self)
            i = int(index) + n if index < 0 else int(index)
            if not 0 <= i < n:
                raise IndexError(f"frame {index} out of range for a sequence of {n} frames")
            index = slice(i, i + 1)
        elif isinstance(index, (np.ndarray, list)):
            index = np.asarray(index)
            if index.dtype == bool and index.shape != (len(self),):
                raise IndexError(f"boolean mask of shape {index.shape} for a sequence of {len(self)} frames")
            if index.dtype != bool and not np.issubdtype(index.dtype, np.integer):
                raise TypeError(f"SmplSequence index arrays must be integer or boolean, not {index.dtype}")
        elif not isinstance(index, slice):
            raise TypeError(f"SmplSequence indices must be int, slice or an index array, not {type(index).__name__}")
        return SmplSequence(
            self.global_orient[index].copy(),
            self.body_pose[index].copy(),
            self.transl[index].copy(),
            self.betas.copy(),
            self.gender,
            self.model,
        )

    @classmethod
    def concat(cls, seqs) -> SmplSequence:
        """Frames of ``seqs`` one after the other; shape, gender and model of the last one (callers concatenate
        frames of one person)."""
        seqs = list(seqs)
        if not seqs:
            raise ValueError("SmplSequence.concat needs at least one sequence")
        last = seqs[-1]
        return cls(np.concatenate([s.global_orient for s in seqs]), np.concatenate([s.body_pose for s in seqs]),
                   np.concatenate([s.transl for s in seqs]), last.betas.copy(), last.gender, last.model)

    def slice(self, start: int, stop: int) -> SmplSequence:
        """Frames ``start`` to ``stop`` (exclusive), like ``seq[start:stop]``."""
        return self[start:stop]

    def copy(self) -> SmplSequence:
        return self[:]

    @classmethod
    def zeros(cls, num_frames: int, betas=None, gender: str = "neutral") -> SmplSequence:
        """Identity pose at the origin for ``num_frames`` frames."""
        return cls(
            np.zeros((num_frames, 3), np.float32),
            np.zeros((num_frames, NUM_BODY_JOINTS, 3), np.float32),
            np.zeros((num_frames, 3), np.float32),
            np.zeros(NUM_BETAS, np.float32) if betas is None else betas,
            gender,
        )

    def validate(self) -> SmplSequence:
        """Raise ValueError if a shape, the frame count or a value is wrong; return self otherwise."""
        t = self.global_orient.shape[0] if self.global_orient.ndim >= 1 else -1
        expected = {
            "global_orient": (t, 3),
            "body_pose": (t, NUM_BODY_JOINTS, 3),
            "transl": (t, 3),
            "betas": (NUM_BETAS,),
        }
        for name, shape in expected.items():
            value = getattr(self, name)
            if value.shape != shape:
                raise ValueError(f"SmplSequence.{name} has shape {value.shape}, expected {shape} (T = {t})")
            if not np.all(np.isfinite(value)):
                bad = int(np.size(value) - np.count_nonzero(np.isfinite(value)))
                raise ValueError(f"SmplSequence.{name} has {bad} non-finite values")
        if self.gender not in ("neutral", "male", "female"):
            raise ValueError(f"SmplSequence.gender must be 'neutral', 'male' or 'female', not {self.gender!r}")
        if self.model != "smpl":
            raise ValueError(f"SmplSequence.model must be 'smpl', not {self.model!r}")
        return self
