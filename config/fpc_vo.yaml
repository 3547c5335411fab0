# fpc_vo parameters (ROS 2 params-file form). The VO core reads everything under
# ros__parameters except the `node:` block, which belongs to the ROS node (fpc_ros/ros/node.py).
# Defaults here equal fpc_ros/core/config.py's dataclass defaults (test/core/test_config.py checks it);
# the meaning of every field is documented there and in docs/vo.md.
/**:                           # any node name, any namespace: applies under a robot's namespace too
  ros__parameters:
    frontend: fpc_net          # fpc_net | classical | sift | orb
    model_path: ""             # empty: the model shipped in fpc_ros/models/fpc_net.onnx
    providers: cpu             # onnxruntime: cpu | cuda
    threads: 1                 # onnxruntime intra-op threads and cv2.setNumThreads (docs/node.md: 1 beats 2 on 2 cores)
    input_scale: 1.0           # fpc_net: run the network on the image enlarged this much (cost ~ scale^2)
    keypoints:
      quantile: 0.9
      min_score: 0.01
      nms_radius_px: 3
      top_k: 1000
      border_px: 8
      subpixel: true
      selection: nms           # nms (window maximum) | greedy (goodFeaturesToTrack's strongest-first selection)
    stereo:
      mode: epipolar           # epipolar (network on the left only) | keypoints (network on both)
      min_disparity_px: 1.0
      max_disparity_px: 160.0
      patch_radius_px: 3
      min_zncc: 0.8
      uniqueness: 0.02
      lr_check_px: 1.0
      row_tolerance_px: 1.5
      min_depth_m: 0.3
      max_depth_m: 200.0
      descriptor_ratio: 0.8
      subpixel: lk             # lk (Gauss-Newton on the right patch: unbiased) | parabola | equiangular
      lk_iterations: 6
      lk_max_shift_px: 1.0
    tracking:
      radius_px: 8.0
      fallback_radius_px: 30.0
      refine_measurements: keyframe_lk   # keypoint | keyframe_lk (the associated detection refined by LK of the keyframe patch)
      lk_measure_window_px: 11
      lk_failed: drop          # drop | keypoint: what a failed keyframe-LK measurement becomes
      iterations: 4            # ICP-like association + P3P rounds
      converged_px: 0.2
      guided_radius_px: 2.5
      refine: none             # none | klt (LK seeded by the prediction moves the search disc)
      bootstrap_klt: true      # LK-refined predictions on frames without a motion prior
      klt_window_px: 21
      klt_levels: 3
      klt_max_shift_px: 80.0
      descriptor_radius_px: 60.0
      descriptor_ratio: 0.85
      max_missed_frames: 2
      keyframe_fraction: 0.6
      keyframe_min_inliers: 80
    pose:
      ransac_iterations: 200
      ransac_reproj_px: 2.0
      ransac_confidence: 0.999
      refine_inlier_px: 1.0    # final LM on the guided re-association
      min_inliers: 12
      max_speed_mps: 40.0
      max_angular_deg_s: 360.0
      lost_motion: constant_velocity   # constant_velocity | hold
      depth_weighting: false   # final refinement weighted by each landmark's stereo depth uncertainty
      covariance: landmarks    # landmarks | residuals: per-frame pose covariance (core/pose.py)
      disparity_sigma_px: 0.2  # depth_weighting, covariance landmarks
      measurement_sigma_px: 0.5
    bundle:                    # windowed bundle adjustment at keyframes (docs/vo.md)
      enabled: true
      window_keyframes: 2
      iterations: 5
      loss: huber              # huber | cauchy
      robust_scale_px: 1.0
      right_x: all             # birth | all: which keyframes' right-image x enter
      estimate_right_cx: true  # self-calibrate the right camera's residual principal-point offset (a disparity bias)
      right_cx_window_keyframes: 3
      right_cx_sigma_px: 0.5   # prior sigma of that offset (prior mean 0: the calibration as given)
      right_cx_deadband_px: 0.07   # estimates within this (or 2 sigma) are not applied
    relocalise:                # after tracking is lost: relocalise against the kept map (docs/vo.md)
      enabled: true            # false: re-initialise from stereo on the lost frame
      max_lost_s: 3.0          # give up (re-initialise at the coasting pose) after this long lost
      max_failed_frames: 6     # ... or after this many frames in a row the kept map did not fit
      min_image_std: 4.0       # frames with less contrast (black, covered) are not tried
      min_sharpness_ratio: 0.4 # frames blurred below this sharpness of the last good image are not tried
      radius_px: 8.0           # association radii: radius_px, radius_px + growth_px_per_s * t lost, doubled
      growth_px_per_s: 10.0
      max_radius_px: 32.0
      klt_max_lost_s: 3.0      # LK-refine the first radius's predictions while lost at most this long
      min_inlier_fraction: 0.5 # accept with this fraction of candidates as inliers ...
      patch_max_lost_s: 1.0    # ... or, within this long, patches matching the last good image's
      min_patch_inliers: 30    # ... with at least this many inliers
      max_accel_mps2: 10.0     # refused further than max(min_deviation_m, a t^2 / 2) from the motion model
      min_deviation_m: 0.5
      keyframe_candidates: 2   # the last keyframes' poses are candidates
      turn_deg_per_s: 10.0     # ... and the motion model turned -/+ this times the time lost (from 3 deg on)
      rounds: 1                # association + P3P rounds after the first, per try
      polish_rounds: 3         # guided refinements repeated on a pose found
      ambiguity_m: 0.5         # poses from different candidates further apart: ambiguous, refused
      ambiguity_deg: 3.0
      max_landmarks: 4000      # kept landmarks (the most recently seen)
    # --- the ROS node (fpc_ros/ros/node.py; docs/node.md); the core ignores this block ---
    node:
      input_namespace: stereo      # inputs <ns>/{left,right}/{image_raw,camera_info}: fpc_convert's topics
      rectified_input: false       # true: subscribe to image_rect, use only camera_info's P
      image_transport: raw         # raw (sensor_msgs/Image) | compressed (CompressedImage on .../image_raw/compressed)
      image_qos: auto              # auto (the publishers' reliability) | sensor_data (best effort) | reliable
      qos_depth: 5
      pair_tolerance_ms: 0.0       # 0: left/right stamps must be equal
      queue: newest                # newest (live: drop what waited) | all (bag: every pair, in order)
      queue_size: 200              # queue all: pairs that may wait
      pair_buffer: 10
      max_stamp_gap_s: 1.0         # a stamp jump forward beyond this (or any jump back) resets pairing + odometry
      frame_prefix: auto           # before every frame id: auto = the node's namespace (/robot1 -> robot1/; none at /)
      odom_frame_id: odom
      base_frame_id: base_link
      camera_frame_id: ""          # "": the left image's header frame_id
      right_camera_frame_id: ""    # "": the right image's header frame_id
      base_T_camera: [0.0, 0.0, 0.0, -0.5, 0.5, -0.5, 0.5]   # x y z qx qy qz qw; REP-103 optical -> body
      publish_tf: true             # /tf odom -> base_link, /tf_static camera mount (needs tf2_msgs)
      path_max_length: 1000
      path_period_s: 0.5           # path messages at most this often (0: every frame), only while subscribed
      lost_covariance: 9999.0
      mono16_shift: 8
      diagnostics_period_s: 1.0
