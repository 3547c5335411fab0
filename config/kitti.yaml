# KITTI odometry preset (1241x376 rectified, fx ~718 px, baseline 0.54 m, 10 Hz, ~1 m per frame).
# Only the values that differ from config/fpc_vo.yaml matter; the rest repeats the defaults.
# Nearest useful depth ~2.2 m (disparity ~176 px); larger association radii for the car's speed.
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
    stereo:
      mode: epipolar           # epipolar (network on the left only) | keypoints (network on both)
      min_disparity_px: 1.0
      max_disparity_px: 180.0
      patch_radius_px: 3
      min_zncc: 0.8
      uniqueness: 0.02
      lr_check_px: 1.0
      row_tolerance_px: 1.5
      min_depth_m: 2.0
      max_depth_m: 200.0
      descriptor_ratio: 0.8
    tracking:
      radius_px: 10.0
      fallback_radius_px: 40.0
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
    # no node: block here: the node then uses its own defaults (fpc_ros/ros/params.py, as in fpc_vo.yaml)
