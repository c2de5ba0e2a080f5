# seeme-train distill: latent consistency distillation (train/distill.py) of a trained DDIM denoiser into a few-step
# student that takes the guidance scale as an input. Data: the denoiser stage's synthetic train windows.
teacher: ""               # teacher checkpoint directory; "" = the shipped seeme_ros/checkpoints/default
data:
  source: synthetic
  episodes: 400           # as the teacher (checkpoints/default metadata)
  val_episodes: 12
  stride: 10
  noise_variants: 2
  cache_dir: ""
  synthetic_config: ""
  real_motion:            # real-motion-world episodes, as the denoiser stage (--real-fraction / --real-datasets);
    fraction: 0.0         # distil a teacher on its own mix: its metadata's data.real_motion
    datasets: [reactidle]
    cache_root: ""
steps: 4000
batch_size: 128
lr: 1.0e-4
warmup_steps: 100
grad_clip: 1.0
ema_decay: 0.95           # target network
origin_steps: 50          # the teacher's DDIM grid (20 training timesteps per jump)
w_min: 1.0                # guidance scales sampled per training latent
w_max: 5.0
huber_c: 0.001
sample_steps: 2           # the student's default sampling steps (diffusion.sample_steps of its checkpoint)
cond_dropout:             # as the teacher's denoiser stage
  interactee: 0.15
  scene: 0.15
  camera: 0.15
  all: 0.1
log_every: 50
ckpt_every: 250
