# Real motion capture: the converted-clip cache (seeme_ros/data/motion_cache.py, RealMotionConfig) and the held-out
# slice. `seeme-convert bvh-dir DIR` converts a BVH dataset once into the cache; every key is required.
fps: 30.0                         # cache frame rate: every clip is resampled to it (rotations by SO(3) SLERP)
residual_threshold_mm: 60.0       # clips whose mean IK residual exceeds this are reported and not cached
ik_iterations: 150                # L-BFGS iterations of the retargeting (data.bvh.retarget)
workers: 2                        # conversion processes
datasets:                         # licence and citation recorded in every clip of that dataset
  - name: bandai
    licence: CC-BY-NC-4.0
    citation: "Kobayashi et al., Motion Capture Dataset for Practical Use of AI-based Motion Editing and Stylization, arXiv 2306.08861 (2023)"
  - name: reactidle
    licence: MIT
    citation: "Atxa Landa et al., Evaluating Idle Animation Believability: a User Perspective, arXiv 2509.05023 (2025)"
  - name: cmu
    licence: CMU-mocap
    citation: "CMU Graphics Lab Motion Capture Database, mocap.cs.cmu.edu (NSF EIA-0196217)"
held_out:                         # clips matching any rule are the held-out slice (never trained on)
  - dataset: bandai               # one acting style, present in both Bandai parts (ds1: 17 contents, ds2: 10)
    field: style
    values: [feminine]
  - dataset: reactidle            # two participants, both their acted and their genuine idle
    field: subject
    values: ["003", "012"]
