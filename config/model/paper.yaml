# SEE-ME as described in the paper (WACV 2025): 9 layers, 4 heads, latent 1 x 256, F = 60 frames.
# The public code's VAE hard-codes 5 layers / 1 head / ff 128; this file follows the paper's text instead.
# Condition dropout and loss weights are training settings (config/train/*.yaml).
window:
  frames: 60
  fps: 30.0
  scene_points: 20000        # the public code feeds 20,000 points to its PointNet
  scene_crop_radius: 3.0     # metres (horizontal) around the headset path and the interactee
  interactee_offset: 0       # > 0: condition on the interactee's future frames (paper Table 5)
  use_camera_trajectory: false
features:
  rotation: axis_angle       # the public code's 75-number frame; see docs for the measured 6d comparison
vae:
  latent_dim: 256
  latent_tokens: 1
  d_model: 256
  layers: 9
  heads: 4
  ff_dim: 1024
  dropout: 0.1
  frame_patch: 1
denoiser:
  d_model: 256
  layers: 9
  heads: 4
  ff_dim: 1024
  dropout: 0.1
  use_interactee: true
  use_scene: true
scene_encoder:
  hidden: [64, 128, 256, 512]
  scale: 0.3
diffusion:
  train_steps: 1000
  beta_start: 0.00085
  beta_end: 0.012
  beta_schedule: scaled_linear
  prediction_type: epsilon
  sample_steps: 20
  eta: 0.0
