# SMPL-family body parameters for one person in one frame.
# Rotations follow SMPL's convention: global_orient rotates the model's canonical rest body (y up, facing +z,
# the body's left at +x) into header.frame_id. All rotations are axis-angle vectors in radians.
std_msgs/Header header        # stamp: time of the frame; frame_id: frame of global_orient and transl
string model                  # "smpl" | "smplh" | "smplx"
string gender                 # "neutral" | "female" | "male"
float32[] betas               # shape coefficients (10 for SMPL)
float32[3] global_orient      # root rotation, axis-angle, radians
float32[] body_pose           # local joint rotations, axis-angle, radians, (J-1)*3 values (69 for SMPL)
float32[3] transl             # root translation, metres
