# seeme-train denoiser: latent diffusion on the frozen VAE's latents, conditioned on the (noisy) interactee, the scene
# (and the headset trajectory when the model config enables it). Model sizes come from the VAE checkpoint.
stage: denoiser
model: ""                # "" = the VAE checkpoint's model config; else one whose frames/fps/features/vae match
vae_dir: ""               # or --vae DIR
data:
  source: synthetic
  episodes: 200
  val_episodes: 12
  stride: 10
  noise_variants: 2       # EgoHMR-style noisy interactee realisations per window (data.synthetic.noisy_interactee)
  cache_dir: ""
  synthetic_config: ""
  real_motion:            # share of real-motion-world episodes (data/real_world.py; train clips of the motion cache)
    fraction: 0.0
    datasets: [reactidle, bandai]
    cache_root: ""        # "" = ~/.cache/seeme_ros/motion
optim:
  lr: 3.0e-4
  weight_decay: 0.0
  batch_size: 128
  steps: 3000
  warmup_steps: 100
  min_lr_ratio: 0.1
  grad_clip: 1.0
cond_dropout:             # per sample; dropped conditions use learned null tokens
  interactee: 0.15
  scene: 0.15
  camera: 0.15
  all: 0.1
log:
  log_every: 50
  val_every: 500
  ckpt_every: 500
  val_windows: 64
  val_steps: 20
amp: true
num_workers: 0
