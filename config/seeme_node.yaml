# Parameters of seeme_node and seeme_lifecycle_node (descriptions: `ros2 param describe /seeme_node <name>`,
# or PARAMS in seeme_ros/ros/node.py). Values of 0 / "" mean "take it from the checkpoint".
seeme_node:
  ros__parameters:
    checkpoint: ""              # "" = the shipped checkpoint (seeme_ros/checkpoints/default)
    device: cpu                 # cpu | cuda | auto
    window_frames: 0            # 0 = the checkpoint's window (60 frames for the paper config)
    stride: 2                   # a new window every 2nd frame; a busy worker skips windows (newest wins)
    between_frames: window      # window = frames between windows wait for the next window that covers them (in
                                # stamp order); latest = published at arrival from the latest window (lower
                                # latency, but estimates can leave out of stamp order: a known limitation)
    num_samples: 1
    num_inference_steps: 20
    guidance_scale: 1.0
    seed: 0
    use_scene: true
    use_interactee: true
    scene_points: 0             # 0 = the checkpoint's
    scene_crop_radius: 0.0      # metres; 0 = the checkpoint's
    interactee_timeout: 0.5     # s
    clock_timeout: 1.0          # s without images before stepping on interactee stamps
    world_frame: world
    camera_frame: headset
    publish_samples: false
    warm_strength: 0.0
    blend_frames: 4
    max_scene_points: 5000000
    marker_lifetime: 0.5
    torch_threads: 1            # intra-op threads; 0 = torch's default (one per core), much slower on 2 busy cores
seeme_lifecycle_node:
  ros__parameters:
    checkpoint: ""
    device: cpu
    window_frames: 0
    stride: 2
    between_frames: window
    num_samples: 1
    num_inference_steps: 20
    guidance_scale: 1.0
    seed: 0
    use_scene: true
    use_interactee: true
    scene_points: 0
    scene_crop_radius: 0.0
    interactee_timeout: 0.5
    clock_timeout: 1.0
    world_frame: world
    camera_frame: headset
    publish_samples: false
    warm_strength: 0.0
    blend_frames: 4
    max_scene_points: 5000000
    marker_lifetime: 0.5
    torch_threads: 1
