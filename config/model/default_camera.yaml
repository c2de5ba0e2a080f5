# Variant of default.yaml with the third condition beyond the paper: the headset camera trajectory over the window
# (position + 6D rotation per frame, canonical frame). Same VAE as default.yaml; only the denoiser differs.
window:
  frames: 60
  fps: 30.0
  scene_points: 256
  scene_crop_radius: 3.0
  interactee_offset: 0
  use_camera_trajectory: true
features:
  rotation: 6d
vae:
  latent_dim: 128
  latent_tokens: 1
  d_model: 96
  layers: 3
  heads: 4
  ff_dim: 192
  dropout: 0.1
  frame_patch: 2          # 2 frames per token: half the VAE cost on CPU (the paper: 1)
denoiser:
  d_model: 128
  layers: 4
  heads: 4
  ff_dim: 256
  dropout: 0.1
  use_interactee: true
  use_scene: true
scene_encoder:
  hidden: [32, 64, 128]
  scale: 0.3
diffusion:
  train_steps: 1000
  beta_start: 0.00085
  beta_end: 0.012
  beta_schedule: scaled_linear
  prediction_type: epsilon
  sample_steps: 20
  eta: 0.0
