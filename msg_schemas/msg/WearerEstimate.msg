# The estimated body of the headset wearer for one headset frame.
# Joints are the 24 SMPL joints in SMPL order; positions in metres, frames per REP 103 (z up).
std_msgs/Header header                         # stamp: the headset frame this estimate is for; frame_id: output frame
SmplParams smpl                                # point estimate
string[] joint_names
geometry_msgs/Point[] joints                   # joint positions, metres, in header.frame_id
geometry_msgs/Quaternion[] joint_orientations  # global joint rotations (for avatar retargeting)
float32[] joint_std                            # per-joint position spread over the samples, metres; empty with one sample
SmplParams[] samples                           # the diffusion hypotheses for this frame; empty when only one is drawn
string interactee_id                           # body_id of the interactee used; "" when none
bool used_interactee
bool used_scene
float32 latency_ms                             # from the trigger frame's arrival to publication
