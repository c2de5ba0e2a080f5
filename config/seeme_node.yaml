# Parameters of seeme_node and seeme_lifecycle_node, and the one place their defaults are written. `/**` matches any
# node name. The schema (description, range, whether it can change while running) is seeme_ros/live/settings.py;
# `ros2 param describe /seeme_node <name>` prints it. Values of 0 / "" mean "take it from the checkpoint".
/**:
  ros__parameters:
    checkpoint: default_lcm     # a directory, or a shipped checkpoint's name (seeme_ros/checkpoints/<name>)
    device: cpu                 # cpu | cuda | auto
    engine: onnx                # onnx | torch
    engine_threads: 1
    window_frames: 0            # 0 = the checkpoint's window (60 frames)
    stride: 2                   # a window every 2nd frame; a busy worker skips windows (newest wins)
    between_frames: latest      # latest = frames between windows leave at arrival from the latest window (in stamp
                                # order); window = they wait for the next window that covers them (README: measured)
    num_samples: 4              # the estimate is the mean of K samples drawn in one batch
    num_inference_steps: 0      # 0 = the checkpoint's own sample_steps (2 for default_lcm)
    guidance_scale: 3.0         # an input of the distilled model: no second batch
    seed: 0
    use_scene: true
    use_interactee: true
    use_camera: true            # the headset trajectory, for checkpoints trained with it
    scene_points: 0             # 0 = the checkpoint's
    scene_crop_radius: 0.0      # metres; 0 = the checkpoint's
    scene_downsample_points: 50000
    interactee_timeout: 0.5     # s
    pose_timeout: 0.5           # s
    clock_timeout: 1.0          # s without images before stepping on interactee stamps
    history: 10.0               # s of pose / interactee samples kept
    world_frame: ""             # "" = adopt the frame of the first headset pose (e.g. map); else inputs in other
                                # frames go through TF, or are rejected
    camera_frame: headset
    latency_budget: 0.033       # s; 0 = no graceful degradation
    frame_deadline: 0.02        # s; with latest, a trigger frame still waiting this long leaves from the latest window
                                # (measured, README: p95 39 -> 25 ms); 0 = it waits for its window
    headset_pose_source: topic  # topic (/headset/pose) | tf (world_frame -> camera_frame) | odometry (/headset/odom)
    stamp_tolerance: 1.0        # s: a frame stamp outside [previous, previous + wall time + this] is an outlier
    new_timeline_frames: 5      # consecutive agreeing outliers = a new timeline (looping bag) or a forward jump
    flush_timeout: 0.5          # s without frames before the unestimated last frames get a window of their own
    scene_min_interval: 1.0     # s: a re-published scene is prepared at most this often (off the executor)
    publish_samples: false
    warm_strength: 0.0          # measured: 0.5 cost +48 mm MPJPE (README)
    blend_frames: 4
    head_anchor: true           # the estimated head follows the headset pose (README: measured)
    headset_eye_forward: 0.09   # m; the offset the synthetic world and the BVH import place the headset at
    headset_eye_up: 0.07        # m
    max_scene_points: 5000000
    marker_lifetime: 0.5
    torch_threads: 1            # intra-op threads; 0 = torch's default (one per core), much slower on 2 busy cores
