"""Body package: SMPL parameters, skeleton, rotations, the kinematic chain, forward kinematics, the smplx adapter
and rigid frames."""

from seeme_ros.body.fk import BuiltinSkeleton, load_body_model, sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.skeleton import JOINT_NAMES, PARENTS

__all__ = ["BuiltinSkeleton", "JOINT_NAMES", "PARENTS", "SmplSequence", "load_body_model", "sequence_joints"]
