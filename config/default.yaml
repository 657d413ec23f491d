# DeepSpatial default configuration. Every key is validated by supervisor/config.py (unknown keys are errors).
# Units are in the names: _m metres, _s seconds, _mps metres/second, _rad radians.
camera:
  translation_m: [0.0, 0.0, 0.5]
  rpy_rad: [0.0, 0.0, 0.0]
  min_range_m: 0.3
  max_range_m: 6.0
  sync_slop_s: 0.02
  depth_unit_m: 0.001   # 16UC1/mono16 counts in metres (README: depth units)
detector:
  model_path: null
  layout: auto
  input_size: 320
  input_aspect: 0.75   # input height / width: 320x256 for a 4:3 camera; 1: square (README)
  score_threshold: 0.3
  iou_threshold: 0.45
  classes: null
  intra_op_threads: 1
  max_rate_hz: 0.0   # 0: detect every frame; 15 with a 30 Hz camera: every other frame coasted (README)
  providers: [CPUExecutionProvider]
lexical:
  crop_fraction: 0.2
  estimator: median
  min_valid_points: 1
  hist_bins: 256
classes:
  dynamic:
  - person
  - bicycle
  - car
  - motorbike
  - aeroplane
  - bus
  - train
  - truck
  - boat
  - bird
  - cat
  - dog
  - horse
  - sheep
  - cow
  - elephant
  - bear
  - zebra
  - giraffe
  - frisbee
  - snowboard
  - sports ball
  - skateboard
  - surfboard
  - tennis racket
  - chair
  alive:
  - person
  - bird
  - cat
  - dog
  - horse
  - sheep
  - cow
  - elephant
  - bear
  - zebra
  - giraffe
tracker:
  kind: kalman
  paper:
    max_distance_m: 0.7
    min_distance_m: 0.035
    max_hist_diff: 30
    max_gap_s: 0.6
  kalman:
    motion_model: cv
    accel_noise_mps2: 2.0
    jerk_noise_mps3: 1.0
    accel_damping_s: 1.0
    measurement_sigma_m: 0.05
    gate_chi2: 13.8
    max_gate_m: 1.5
    max_hist_diff: 60
    confirm_s: 0.1            # seconds of measurements (at least two) before a track is confirmed
    max_coast_s: 0.5          # a lost track is deleted this long after its last measurement
    manoeuvre_speed_mps: 1.5  # sigma of a velocity change between two measurements (0: off)
    manoeuvre_cost: 4.0
    manoeuvre_min_s: 0.066    # the manoeuvre may have begun this long ago at least (a 15 Hz frame)
    initial_speed_sigma_mps: 1.5
    # R per token from its camera depth z (stereo: sigma = base + max(k z^2, bearing z)); fixed: measurement_sigma_m
    measurement_model: fixed
    depth_sigma_base_m: 0.01
    depth_sigma_k_per_m: 0.0025
    bearing_sigma_rad: 0.006
    # still or moving: velocity significant against sensor noise (2 dof chi2), hysteresis, speed floor
    motion_chi2: 5.99
    motion_hold_chi2: 2.0
    motion_min_speed_mps: 0.1
    motion_test: camera   # camera: tracks fed by camera tokens; all: replayed annotations too
prediction:
  kind: adaptive
  horizons_s: [1.0, 3.0, 5.0]
  adaptive:                 # learned online from the scene's matured predictions (README: prediction)
    windows_s: [0.4, 0.0, 0.8, 1.2, 1.6, 2.4]   # velocity fits; the first is the prior
    shrinks: [1.0, 0.98, 0.96, 0.94, 0.92, 0.9, 0.87, 0.84, 0.8]
    confidence_z: 4.0       # a candidate replaces the prior only this many standard errors better
    min_gain: 0.02          # and by at least this share of the prior's mean error
    min_matured: 30
    min_measurements: 8      # a prediction is scored if its track had this many measurements (SPEC 9.1's history)
    quantile_window: 1000
    prior_quantile: 0.3
    sigma_floor_mps: 0.2
  damped:                   # velocity and acceleration damped and capped (README: prediction)
    accel_time_constant_s: 0.5
    velocity_time_constant_s: 30.0
    max_accel_mps2: 1.5
    max_speed_mps: 3.0
    speed_sigma_mps: 0.25
  cv:
    speed_sigma_mps: 0.25
  paper:
    speed_sigma_mps: 0.25
collision:
  threshold_m: 0.5
  class_thresholds_m: {}
  alive_threshold_m: 0.7
  cpa_step_s: 0.1           # the closest-approach search's grid between horizons
policy:
  kind: paper
  paper:
    moving_speed_mps: 0.1
    clear_distance_m: 0.5
    closest_approach: true
    still_horizon_s: 3.0
  stop_circle:
    radius_m: 1.0
  ttc:
    max_decel_mps2: 0.8
    stop_ttc_s: 1.0
    slow_ttc_s: 4.0
    min_scale: 0.2
supervisor:
  perception_timeout_s: 0.5
  odom_timeout_s: 0.5
  cmd_timeout_s: 0.5
  trigger_cycles: 1
  trigger_min_s: 0.05     # and lasting this long: one frame at 15 Hz, two at 30 Hz
  release_cycles: 3
  resume_hold_s: 1.0
  latch_faults: false
  watchdog_hz: 20.0
  stop_pub_timeout_s: 2.0   # zeros this long after the last command, then silence
robot:
  radius_m: 0.3             # the footprint (or polygon: [[x, y], ...] corners in base_link)
coverage:                   # a command into ground no camera saw within max_age_s (README: Where no camera sees)
  horizon_s: 1.0
  max_age_s: 1.0
  unseen: slow              # slow | stop | allow (allow only logs)
  unseen_speed_mps: 0.1
  near_m: 0.3
  lead_s: 0.5
events:
  path: deepspatial_events.sqlite
  queue_size: 10000
  snapshot_s: 5.0
  retention_days: 30.0
  max_size_mb: 512.0       # floors: retention_days >= 1, max_size_mb >= 16 (recording.quota_mb too)
recording:  # episode recordings (MCAP): N s before each episode, M s after, a few frames a second, a disk quota
  enabled: true
  dir: null  # null: "<event log stem>_recordings" beside the event log
  before_s: 10.0
  after_s: 5.0
  frame_hz: 2.0
  frame_width_px: 320
  jpeg_quality: 75
  quota_mb: 1024.0
  queue_size: 16
  buffer_mb: 64.0
  isolation: process  # deepspatial run: frames, JPEG and MCAP in a child process (thread: in the gate's)
  nice: 10
  idle_priority: true  # Linux SCHED_IDLE: the recorder only takes CPU time that nothing else wants
api:
  enabled: true
  host: 127.0.0.1
  port: 8080
  token_file: null
  max_body_bytes: 65536
  stream_hz: 5.0
  cors_origins: []
  isolation: process
  nice: 10
ros:
  # relative names resolve under the node's namespace (-r __ns:=/robot1); none: /camera/..., /odom, /deepspatial/...
  color_topic: camera/camera/color/image_raw
  depth_topic: camera/camera/aligned_depth_to_color/image_raw
  camera_info_topic: camera/camera/color/camera_info
  odom_topic: odom
  cmd_in_topic: cmd_vel_smoothed
  cmd_out_topic: cmd_vel
  cmd_in_stamped: false
  cmd_out_stamped: false
  base_frame_id: base_link
  max_future_stamp_s: 0.2
  odom_history_s: 2.0
  tokens_topic: deepspatial/tokens
  tracks_topic: deepspatial/tracks
  markers_topic: deepspatial/markers
  odom_frame_id: odom
  odom_wait_s: 0.1
  diagnostics_period_s: 1.0
  # every setting here is also a parameter of the node that holds the config (deepspatial_supervisor, or
  # deepspatial_perception alone): `--ros-args -p policy.kind:=ttc` at start; true lets `ros2 param set`
  # change the live settings while running, in the safe direction only (README: Configuration)
  live_parameters: false

