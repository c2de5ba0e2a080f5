"""Which frame is the world, and how an input in some frame gets there (the node's frame policy).

- ``world_frame`` set: inputs in it are taken as they are; an interactee (or scene) in ``camera_frame`` or its
  ``_optical`` frame is moved with the headset pose; any other frame goes through TF when a transform to the world is
  available at the input's stamp, else it is rejected with a reason that names the parameter to set.
- ``world_frame`` empty: the frame of the first headset pose is adopted (``adopted`` is set once; the node logs it
  and puts it into /diagnostics). Before that, inputs in the camera frames are taken (a static camera: camera frame ==
  world), and the outputs are stamped with ``camera_frame``; other frames wait (a scene is kept until the world is
  known) or are rejected.
- Headset poses that arrive but are rejected block the static-camera fallback: ``pose_blocked`` gives the reason
  while, within the last ``BLOCK_S`` seconds, a pose was rejected and none was accepted for ``pose_timeout``.

No rclpy here: TF lookups go through ``tf`` (``ros.tf_listener.TfListener`` or anything with ``lookup`` / ``root``).
"""

from __future__ import annotations

import numpy as np

from seeme_ros.live.tf import Rigid, apply_to_pose

BLOCK_S = 2.0  # a rejected pose blocks estimates for this long (s, wall clock) unless a pose is accepted


class FrameRejected(ValueError):
    pass


class WorldFrames:
    def __init__(self, world_frame: str, camera_frame: str, tf=None):
        self.configured = world_frame
        self.camera = camera_frame
        self.tf = tf
        self.adopted = ""
        self.last_pose_rejected: float | None = None
        self.last_pose_accepted: float | None = None
        self.pose_reject_reason = ""

    @property
    def world(self) -> str:
        """The world frame, or "" while it is still to be adopted."""
        return self.configured or self.adopted

    @property
    def output_frame(self) -> str:
        return self.world or self.camera

    def adopt(self, frame_id: str) -> bool:
        """Adopt ``frame_id`` as the world (empty world_frame, first pose). True when it was adopted now."""
        if self.world or not frame_id:
            return False
        self.adopted = frame_id
        return True

    def camera_kind(self, frame_id: str) -> str | None:
        return {self.camera: "camera", f"{self.camera}_optical": "optical"}.get(frame_id)

    def _tf_to_world(self, frame_id: str, stamp_ns: int, what: str) -> Rigid:
        if self.tf is None:
            raise FrameRejected(f"{what} frame_id {frame_id!r} is not the world frame {self.world!r} (no TF listener)")
        try:
            return self.tf.lookup(self.world, frame_id, stamp_ns)
        except LookupError as exc:
            hint = f"set world_frame:={frame_id}" if not self.adopted else f"publish TF {self.world} -> {frame_id}"
            raise FrameRejected(f"{what} frame_id {frame_id!r} is not the world frame {self.world!r} and TF has no "
                                f"transform ({exc}); {hint}") from None  # fmt: skip

    def pose_to_world(self, frame_id: str, stamp_ns: int, position, quat_xyzw) -> tuple[np.ndarray, np.ndarray]:
        """A headset pose in ``frame_id`` -> the world (adopting ``frame_id`` first when the world is unset)."""
        if not frame_id:
            raise FrameRejected("headset pose has an empty frame_id")
        self.adopt(frame_id)
        if frame_id == self.world:
            return np.asarray(position, np.float64), np.asarray(quat_xyzw, np.float64)
        return apply_to_pose(self._tf_to_world(frame_id, stamp_ns, "headset pose"), position, quat_xyzw)

    def input_frame(self, frame_id: str, stamp_ns: int, what: str) -> tuple[str, Rigid | None]:
        """Where an interactee / scene in ``frame_id`` is: ("world", None), ("camera" | "optical", None) (moved with
        the headset pose), or ("world", rigid map frame_id -> world) through TF. Raises FrameRejected."""
        if frame_id and frame_id == self.world:
            return "world", None
        kind = self.camera_kind(frame_id)
        if kind is not None:
            return kind, None
        if not self.world:
            raise FrameRejected(f"{what} frame_id {frame_id!r}: the world frame is not known yet (world_frame is "
                                f"empty and no headset pose came); publish the pose or set world_frame")  # fmt: skip
        return "world", self._tf_to_world(frame_id, stamp_ns, what)

    # --- headset poses that arrive but are rejected ------------------------------------------------------------

    def note_pose(self, accepted: bool, now: float, reason: str = "") -> None:
        if accepted:
            self.last_pose_accepted = now
        else:
            self.last_pose_rejected = now
            self.pose_reject_reason = reason

    def pose_blocked(self, now: float, pose_timeout: float) -> str:
        """Why estimates are withheld (headset poses arrive but are rejected), or ""."""
        if self.last_pose_rejected is None or now - self.last_pose_rejected > BLOCK_S:
            return ""
        if self.last_pose_accepted is not None and now - self.last_pose_accepted <= pose_timeout:
            return ""
        return (f"headset poses arrive but are rejected ({self.pose_reject_reason}); no estimates are published "
                f"(set world_frame, or publish the TF to it)")  # fmt: skip
