# seeme-train vae: motion VAE on wearer and interactee windows of synthetic episodes.
stage: vae
model: default            # config/model/<name>.yaml
data:
  source: synthetic
  episodes: 200
  val_episodes: 12
  stride: 10
  noise_variants: 0       # the VAE learns clean motion
  cache_dir: ""
  synthetic_config: ""    # "" = config/data/synthetic.yaml
  real_motion:            # share of real-motion-world episodes (data/real_world.py; train clips of the motion cache)
    fraction: 0.0
    datasets: [reactidle, bandai]
    cache_root: ""        # "" = ~/.cache/seeme_ros/motion
optim:
  lr: 3.0e-4
  weight_decay: 0.0
  batch_size: 64
  steps: 2000
  warmup_steps: 100
  min_lr_ratio: 0.1
  grad_clip: 1.0
loss:
  feature: 1.0
  joints: 1.0
  transl: 1.0
  kl: 1.0e-4
  smooth_beta: 0.01
log:
  log_every: 50
  val_every: 500
  ckpt_every: 500
  val_windows: 128
  val_steps: 20
amp: true
num_workers: 0
