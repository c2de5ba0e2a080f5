# Synthetic two-person interaction generator (seeme_ros/data/synthetic/, SyntheticConfig).
# Every key is required (the dataclass has no defaults: the values are written here only); unknown keys are rejected.
fps: 30.0
episode_seconds: 10.0            # 300 frames at 30 fps
scene_points: 20000              # surface samples of floor, walls and furniture (tops and sides)
scene_noise_m: 0.005             # Gaussian noise on the scene points
furniture_point_weight: 2.0      # furniture surfaces get this many times more points per square metre
camera_jitter_pos_m: 0.002       # headset tracking jitter on the wearer's head pose (0 = exact)
camera_jitter_rot_deg: 0.2
height_range: [1.50, 1.95]       # body height (betas[0] of the built-in skeleton)
speed_range: [0.6, 1.5]          # preferred walking speed, m/s
conversation_distance: [0.9, 1.6]  # pelvis-to-pelvis distance drawn for standing conversations
handover_distance: [0.75, 0.95]
side_by_side_distance: [0.6, 1.0]
room_size: [3.5, 9.0]            # each side of the rectangular floor, m
wall_height: [2.4, 3.0]
floor_height: [-1.0, 1.0]        # world z of the floor
world_offset_m: 5.0              # room corner drawn in [-x, x]^2 (plus a random rotation about z)
two_phase_prob: 0.5              # chance that a scenario gets its optional second phase
scenarios:                       # relative weights of the scenario families
  approach: 0.25
  conversation: 0.15
  side_by_side: 0.2
  sitting: 0.25
  handover: 0.15
splits:                          # disjoint seed ranges [start, start + size)
  train_start: 0
  val_start: 1000000
  test_start: 2000000
  size: 1000000
noise:                           # noisy_interactee: EgoHMR-style estimate of the interactee
  orient_sigma_deg: 4.0
  pose_sigma_deg: 6.0
  correlation_frames: 3.0
  transl_sigma_m: 0.03
  transl_sigma_per_m: 0.03
  depth_factor: 2.0
  betas_sigma: 0.1
  dropout_rate_hz: 0.15
  dropout_frames: [4, 30]
  fov_deg: 64.0
