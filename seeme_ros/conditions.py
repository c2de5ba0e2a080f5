"""The conditioning settings: which conditions (the interactee, the scene cloud, the headset trajectory) each named
setting gives the model. One table for training validation (``train/validation.py``), ``seeme-eval``
(``eval/runner.py``) and the model card, so a setting means the same thing everywhere.

- ``full``: everything the checkpoint was trained with.
- ``no_scene`` / ``no_interactee``: that condition replaced by its null token.
- ``uncond``: baseline (b), the unconditional model: null interactee, scene *and* headset-trajectory tokens (the last
  only matters for checkpoints trained with ``window.use_camera_trajectory``).
- ``future``: ``full`` on a checkpoint trained with ``window.interactee_offset > 0`` (later interactee frames).
- ``mean_pose``: baseline (a); it uses the interactee only to place and turn the training set's mean pose.

A condition the checkpoint was not trained with stays off whatever the table says (``Estimator.estimate``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Conditions:
    interactee: bool
    scene: bool
    camera: bool  # the headset trajectory

    def estimate_kwargs(self) -> dict[str, bool]:
        """Keyword arguments of ``Estimator.estimate`` that switch these conditions."""
        return {"use_interactee": self.interactee, "use_scene": self.scene, "use_camera": self.camera}


CONDITIONS: dict[str, Conditions] = {
    "full": Conditions(interactee=True, scene=True, camera=True),
    "no_scene": Conditions(interactee=True, scene=False, camera=True),
    "no_interactee": Conditions(interactee=False, scene=True, camera=True),
    "uncond": Conditions(interactee=False, scene=False, camera=False),
    "future": Conditions(interactee=True, scene=True, camera=True),
    "mean_pose": Conditions(interactee=True, scene=False, camera=True),
}
SETTINGS = tuple(CONDITIONS)  # ("full", "no_scene", "no_interactee", "uncond", "future", "mean_pose")
MODEL_SETTINGS = SETTINGS[:4]  # the ablations one checkpoint serves (no extra checkpoint or baseline fit)
