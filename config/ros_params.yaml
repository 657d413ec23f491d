# DeepSpatial as ROS 2 parameters: deepspatial run --ros-args --params-file THIS_FILE
# (written by `deepspatial config --ros-params`; which settings are live: README, Configuration)
/**:
  ros__parameters:
    use_sim_time: false
    camera:
      min_range_m: 0.3
      max_range_m: 6.0
      translation_m:
      - 0.0
      - 0.0
      - 0.5
      rpy_rad:
      - 0.0
      - 0.0
      - 0.0
      sync_slop_s: 0.02
      depth_unit_m: 0.001
    detector:
      layout: auto
      input_size: 320
      input_aspect: 0.75
      score_threshold: 0.3
      iou_threshold: 0.45
      intra_op_threads: 1
      max_rate_hz: 0.0
      providers:
      - CPUExecutionProvider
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
        measurement_model: fixed
        depth_sigma_base_m: 0.01
        depth_sigma_k_per_m: 0.0025
        bearing_sigma_rad: 0.006
        motion_chi2: 5.99
        motion_hold_chi2: 2.0
        motion_min_speed_mps: 0.1
        motion_test: camera
        gate_chi2: 13.8
        max_gate_m: 1.5
        max_hist_diff: 60
        hist_cost_weight: 1.0
        manoeuvre_speed_mps: 1.5
        manoeuvre_cost: 4.0
        manoeuvre_min_s: 0.066
        confirm_s: 0.1
        max_coast_s: 0.5
        initial_speed_sigma_mps: 1.5
        initial_accel_sigma_mps2: 1.0
    prediction:
      kind: adaptive
      horizons_s:
      - 1.0
      - 3.0
      - 5.0
      adaptive:
        windows_s:
        - 0.4
        - 0.0
        - 0.8
        - 1.2
        - 1.6
        - 2.4
        shrinks:
        - 1.0
        - 0.98
        - 0.96
        - 0.94
        - 0.92
        - 0.9
        - 0.87
        - 0.84
        - 0.8
        confidence_z: 4.0
        min_gain: 0.02
        min_matured: 30
        min_measurements: 8
        quantile_window: 1000
        prior_quantile: 0.3
        sigma_floor_mps: 0.2
      damped:
        speed_sigma_mps: 0.25
        accel_time_constant_s: 0.5
        velocity_time_constant_s: 30.0
        max_accel_mps2: 1.5
        max_speed_mps: 3.0
      cv:
        speed_sigma_mps: 0.25
      paper:
        speed_sigma_mps: 0.25
    collision:
      threshold_m: 0.5
      alive_threshold_m: 0.7
      cpa_step_s: 0.1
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
      trigger_min_s: 0.05
      release_cycles: 3
      resume_hold_s: 1.0
      latch_faults: false
      watchdog_hz: 20.0
      stop_pub_timeout_s: 2.0
    events:
      path: deepspatial_events.sqlite
      queue_size: 10000
      snapshot_s: 5.0
      retention_days: 30.0
      max_size_mb: 512.0
    recording:
      enabled: true
      before_s: 10.0
      after_s: 5.0
      frame_hz: 2.0
      frame_width_px: 320
      jpeg_quality: 75
      quota_mb: 1024.0
      queue_size: 16
      buffer_mb: 64.0
      isolation: process
      nice: 10
      idle_priority: true
    api:
      enabled: true
      host: 127.0.0.1
      port: 8080
      max_body_bytes: 65536
      stream_hz: 5.0
      isolation: process
      nice: 10
    ros:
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
      live_parameters: false
    fleet:
      enabled: false
      batch_rows: 200
      poll_s: 2.0
      max_backoff_s: 30.0
      max_recording_mb: 256.0
      recording_wait_s: 60.0
      nice: 10
    robot:
      radius_m: 0.3
    coverage:
      horizon_s: 1.0
      max_age_s: 1.0
      unseen: slow
      unseen_speed_mps: 0.1
      near_m: 0.3
      lead_s: 0.5
