"""Mutation benchmark: how many one-token bugs in a module do the tests written for it catch?

MODULES covers every module of core/, ros/, tools/ and datasets/, plus eval/metrics, eval/align,
eval/repeatability, train/losses and train/teacher, each with the test files that exercise it.
Each module is mutated by mutmut (the ``dev`` extra) in a private copy of the tree (never in the
checkout: other work goes on there), against those test files only, and the killed / survived
counts and the names of the survivors are printed. Not part of CI (minutes per module on two
cores): run it before a release, under ``nice``. docs/testing.md quotes its tables.

    nice -n 10 python -m fpc_ros.eval.mutation --modules stereo,pose --jobs 2 --json out/mutation.json
    mutmut show NAME   (in the printed work folder) shows one mutant's diff

By default the mutants that only rewrite a string literal's text (``string.wrap``, ``string.lower``,
``string.upper``: error and log messages, for the most part) are not generated; ``--strings`` keeps
them. Mutants judged equivalent (no input can tell them apart) are listed by name in EQUIVALENT
with the reason, and left out of the counts.

``--sample N`` runs a seeded random sample (``--seed``, default 0) of N of a module's generated
mutants, equivalents excluded, instead of all of them: the killed % then comes with the sample
size and a 95 % Wilson interval, and the table marks the row as a sample. The mutants are listed
by a first ``mutmut run`` with a pattern that matches none (it generates them and collects the
test statistics, then stops), and the sample is run by name.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.errors import InputError

REPO = Path(__file__).resolve().parents[2]

#: module key -> (file to mutate, its own test files)
MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "stereo": ("fpc_ros/core/stereo.py", ("test/core/test_stereo.py", "test/core/test_disparity_bias.py",
                                              "test/core/test_stereo_mutants.py", "test/core/test_meaning_stereo.py")),
    "pose": ("fpc_ros/core/pose.py", ("test/core/test_pose.py", "test/core/test_pose_mutants.py")),
    "tracking": ("fpc_ros/core/tracking.py", ("test/core/test_tracking.py", "test/core/test_tracking_mutants.py",
                                                  "test/core/test_meaning_tracking.py")),
    "keypoints": ("fpc_ros/core/keypoints.py", ("test/core/test_keypoints.py", "test/core/test_keypoint_selection.py",
                                                    "test/core/test_keypoints_mutants.py", "test/core/test_meaning_keypoints.py")),
    "heatmap": ("fpc_ros/core/heatmap.py", ("test/core/test_heatmap.py", "test/core/test_heatmap_mutants.py")),
    "metrics": ("fpc_ros/eval/metrics.py", ("test/eval/test_metrics.py", "test/eval/test_metrics_mutants.py")),
    "repeatability": ("fpc_ros/eval/repeatability.py", ("test/eval/test_repeatability.py",)),
    # every other module of core/, ros/, tools/ and datasets/, plus eval/align, train/losses and train/teacher:
    # key 'package.module'; the tests are the ones that exercise it (its own file(s), the behaviour tests
    # written against its classes of bugs, and the callers' tests where it has no file of its own)
    **{f"core.{m}": (f"fpc_ros/core/{m}.py", t) for m, t in {
        "bundle": ("test/core/test_bundle.py", "test/core/test_right_cx_birge.py", "test/core/test_blind_bundle.py",
                   "test/core/test_bundle_mutants.py", "test/core/test_meaning_bundle.py"),
        "calibration": ("test/core/test_calibration.py", "test/core/test_calibration_is_rectified.py",
                        "test/core/test_calibration_mutants.py", "test/core/test_blind_calibration.py",
                        "test/core/test_blind_intrinsics.py", "test/core/test_meaning_calibration.py"),
        "config": ("test/core/test_config.py", "test/core/test_config_mutants.py", "test/core/test_blind_config_types.py",
                   "test/core/test_meaning_config.py"),
        "covariance": ("test/core/test_covariance.py", "test/core/test_motion_covariance.py",
                       "test/core/test_relocalise_gates.py", "test/core/test_blind_covariance.py",
                       "test/core/test_blind_drift_covariance.py", "test/core/test_covariance_mutants.py",
                       "test/core/test_meaning_covariance.py"),
        "fileio": ("test/core/test_fileio.py", "test/core/test_fileio_mutants.py", "test/core/test_meaning_fileio.py"),
        "frontends": ("test/core/test_frontends.py", "test/core/test_frontends_mutants.py",
                      "test/core/test_meaning_frontends.py"),
        "geometry": ("test/core/test_geometry.py", "test/train/test_geometry_supervision.py",
                     "test/core/test_geometry_mutants.py", "test/core/test_blind_geometry.py",
                     "test/core/test_meaning_geometry.py"),
        "homography": ("test/train/test_geometry_supervision.py", "test/eval/test_repeatability.py",
                       "test/core/test_homography_mutants.py", "test/core/test_meaning_homography.py"),
        "landmarks": ("test/core/test_landmarks.py", "test/core/test_landmark_pruning.py",
                      "test/core/test_landmark_map_contracts.py", "test/core/test_meaning_landmarks.py"),
        "odometry": ("test/core/test_odometry.py", "test/core/test_odometry_gates.py",
                     "test/core/test_odometry_mutants.py", "test/core/test_blind_frame_covariance.py",
                     "test/core/test_blind_coast_interval.py", "test/core/test_meaning_odometry.py"),
        "relocalise": ("test/core/test_odometry.py", "test/core/test_relocalise_mutants.py",
                       "test/core/test_relocalise_gates.py", "test/core/test_relocalise_votes.py",
                       "test/core/test_meaning_relocalise.py"),
        "stamps": ("test/ros/test_ros_convert.py", "test/core/test_meaning_stamps.py"),
    }.items()},
    **{f"ros.{m}": (f"fpc_ros/ros/{m}.py", t) for m, t in {
        "convert": ("test/ros/test_ros_convert.py", "test/ros/test_convert_mutants.py", "test/ros/test_meaning_ros_convert.py"),
        "diagnostics": ("test/ros/test_diagnostics.py", "test/ros/test_diagnostics_mutants.py",
                        "test/ros/test_meaning_diagnostics.py"),
        "fifo": ("test/ros/test_pairing.py", "test/ros/test_transport.py", "test/ros/test_fifo_mutants.py",
                 "test/ros/test_meaning_fifo.py"),
        "inputs": ("test/ros/test_inputs_tolerance.py", "test/ros/test_input_qos.py", "test/ros/test_inputs_mutants.py",
                   "test/ros/test_meaning_inputs.py"),
        "node": ("test/ros/test_node.py", "test/ros/test_node_logs.py", "test/ros/test_node_mutants.py",
                 "test/ros/test_meaning_node.py"),
        "outputs": ("test/ros/test_node.py", "test/ros/test_outputs_mutants.py", "test/ros/test_meaning_outputs.py"),
        "pairing": ("test/ros/test_pairing.py", "test/ros/test_pairing_stamp.py", "test/ros/test_pairing_bounds.py"),
        "params": ("test/ros/test_node.py", "test/ros/test_inputs_tolerance.py", "test/ros/test_params_mutants.py",
                   "test/ros/test_blind_mount_quaternion.py", "test/ros/test_meaning_params.py"),
        "stats": ("test/ros/test_pairing.py", "test/ros/test_stats_mutants.py"),
        "tf": ("test/ros/test_tf.py", "test/ros/test_tf_second_parent.py", "test/ros/test_tf_mutants.py",
               "test/ros/test_meaning_tf.py"),
        "transport": ("test/ros/test_transport.py", "test/ros/test_transport_mutants.py", "test/ros/test_meaning_transport.py"),
    }.items()},
    **{f"tools.{m}": (f"fpc_ros/tools/{m}.py", t) for m, t in {
        "bench_delivery": ("test/tools/test_bench_delivery.py", "test/ros/test_input_qos.py",
                           "test/tools/test_bench_delivery_mutants.py"),
        "bench_node": ("test/tools/test_bench_node.py", "test/tools/test_bench_node_mutants.py"),
        "bench_startup": ("test/tools/test_bench_delivery.py", "test/tools/test_bench_startup_mutants.py"),
        "evaluate": ("test/tools/test_evaluate.py", "test/tools/test_evaluate_mutants.py", "test/tools/test_meaning_evaluate.py"),
        "record": ("test/tools/test_record.py", "test/tools/test_record_durability.py",
                   "test/reliability/test_recorder_faults.py", "test/tools/test_record_mutants.py",
                   "test/tools/test_meaning_record.py"),
        "replay": ("test/tools/test_replay.py", "test/tools/test_replay_mutants.py", "test/tools/test_meaning_replay.py"),
        "results_doc": ("test/tools/test_results_doc.py", "test/tools/test_meaning_results_doc.py"),
        "sweep": ("test/tools/test_sweep.py", "test/tools/test_sweep_mutants.py"),
    }.items()},
    **{f"datasets.{m}": (f"fpc_ros/datasets/{m}.py", t) for m, t in {
        "bag": ("test/datasets/test_bag.py", "test/datasets/test_bag_compressed.py",
                "test/datasets/test_bag_first_calibration.py", "test/datasets/test_bag_mutants.py",
                "test/datasets/test_meaning_bag.py"),
        "base": ("test/datasets/test_kitti.py", "test/datasets/test_euroc.py", "test/datasets/test_base_mutants.py",
                 "test/datasets/test_blind_frames.py", "test/datasets/test_meaning_base.py"),
        "convert": ("test/datasets/test_convert.py", "test/datasets/test_dataset_convert_mutants.py",
                    "test/datasets/test_meaning_convert.py"),
        "euroc": ("test/datasets/test_euroc.py", "test/datasets/test_euroc_mutants.py",
                  "test/datasets/test_meaning_euroc.py"),
        "kitti": ("test/datasets/test_kitti.py", "test/datasets/test_kitti_mutants.py", "test/datasets/test_blind_kitti_calib.py",
                  "test/datasets/test_meaning_kitti.py"),
        "mcap_safe": ("test/tools/test_record_durability.py", "test/reliability/test_recorder_faults.py",
                      "test/reliability/test_data_safety.py", "test/datasets/test_mcap_safe_mutants.py",
                      "test/datasets/test_blind_chunk_timer.py", "test/datasets/test_meaning_mcap_safe.py"),
        "photos": ("test/train/test_geometry_supervision.py", "test/datasets/test_photos_mutants.py"),
        "raycast": ("test/datasets/test_synthetic.py", "test/datasets/test_raycast_mutants.py",
                    "test/datasets/test_meaning_raycast.py"),
        "scenes": ("test/datasets/test_synthetic.py", "test/datasets/test_scenes_mutants.py",
                   "test/datasets/test_meaning_scenes.py"),
        "synthetic": ("test/datasets/test_synthetic.py", "test/datasets/test_synthetic_mutants.py",
                      "test/datasets/test_meaning_synthetic.py"),
        "textures": ("test/datasets/test_synthetic.py", "test/datasets/test_scenes_mutants.py",
                     "test/datasets/test_textures_mutants.py", "test/datasets/test_meaning_textures.py"),
        "world": ("test/datasets/test_synthetic.py", "test/datasets/test_scenes_mutants.py",
                  "test/datasets/test_world_mutants.py"),
    }.items()},
    "eval.align": ("fpc_ros/eval/align.py", ("test/eval/test_align.py", "test/eval/test_align_angles.py",
                                          "test/eval/test_align_contracts.py", "test/eval/test_blind_ecc_aspect.py",
                                          "test/eval/test_meaning_align.py")),
    "train.losses": ("fpc_ros/train/losses.py", ("test/train/test_losses.py", "test/train/test_kl_direction.py",
                                                 "test/train/test_geometry_supervision.py",
                                                 "test/train/test_losses_mutants.py", "test/train/test_blind_cell_mask.py",
                                                 "test/train/test_blind_warp_valid.py", "test/train/test_meaning_losses.py",
                                                 "test/train/test_blind_phase2_direction.py")),
    "train.teacher": ("fpc_ros/train/teacher.py", ("test/train/test_teacher_floor.py", "test/eval/test_detectors.py",
                                                   "test/train/test_data.py", "test/train/test_teacher_mutants.py",
                                                   "test/train/test_meaning_teacher.py")),
}

#: module key -> tests of its files left out of the benchmark (the full suite still runs them).
#: metrics: the KITTI 00 evo comparison takes 36 s a mutant (the generated-trajectory evo comparison,
#: 2 s, and test_metrics_mutants.py's hand-computed cases stay in). heatmap: the tests that build and
#: export a torch FPC-Net (20-40 s of torch in every fresh session, and torch is not fork-safe in
#: mutmut's forked workers); test_heatmap_mutants.py checks the same functions on ONNX graphs with
#: closed-form outputs, without torch.
_TORCH_HEATMAP = ("test_wrapper_equals_torch_bicubic_sigmoid", "test_logits_stride", "test_model_errors",
                  "test_wrong_io_names", "test_input_scale_runs_the_network_on_the_resized_image",
                  "test_input_scale_one_is_the_plain_model", "test_input_scale_errors",
                  "test_heatmap_with_a_real_dynamic_range_equals_torch",
                  "test_input_scale_two_against_an_independent_reference")
DESELECT: dict[str, tuple[str, ...]] = {
    "metrics": ("test/eval/test_metrics.py::test_kitti00_orbslam_matches_evo",),
    "heatmap": tuple(f"test/core/test_heatmap.py::{t}" for t in _TORCH_HEATMAP),
    # a phase-3 training run on rendered pairs (55 s a mutant); the module's own geometry tests stay in
    **{k: ("test/train/test_geometry_supervision.py::test_rendered_pairs_and_phase3_training",)
       for k in ("core.geometry", "core.homography", "train.losses", "datasets.photos")},
    # launch_scripts/env.sh (a shell script) is not in the copy and no mutant of these modules can change it
    **{k: ("test/ros/test_transport.py::test_env_sh_sets_the_profile_only_when_the_user_has_none",)
       for k in ("ros.fifo", "ros.transport")},
    # starts fpc_vo through launch_scripts/fpc_vo.sh (not in the copy) in another process, whose calls mutmut's
    # per-test coverage does not see; the in-process TF tests of test_tf.py stay
    "ros.tf": ("test/ros/test_tf.py::test_second_process_sees_tf_and_tf_static_by_default",),
    # reads the real data beside the checkout (bench_node.DEFAULT_DATA, parents[3] / shared / data), which the
    # copy is not: it fails there, and mutmut then runs nothing
    "tools.bench_node": ("test/tools/test_bench_node.py::test_real_sequence_with_the_recorder_reports_delivery",),
    # 5-9 s each a mutant: a recorder killed in a child process (the repair of a cut-off bag is checked in-process by
    # test_data_safety.py and test_mcap_safe_mutants.py), a DDS flood into a small reader queue, and rendering
    # sequences for --overwrite
    "datasets.mcap_safe": ("test/reliability/test_recorder_faults.py::test_recorder_killed_mid_run_keeps_every_complete_chunk",
                           "test/reliability/test_recorder_faults.py::test_a_flood_that_overflows_the_reader_is_counted_as_lost",
                           "test/reliability/test_data_safety.py::test_render_overwrite_replaces_only_what_it_wrote",
                           "test/reliability/test_data_safety.py::test_write_bag_overwrite_replaces_only_a_bag"),
}

#: modules whose tests run torch or onnxruntime sessions: a mutant worker forked from mutmut's main
#: process (which ran the tests once for its statistics) blocks for ever on a lock the parent's threads
#: held (seen: core.homography, one thread waiting on a futex, 0 % CPU, so mutmut's CPU-time limit never
#: fires); these run with mutmut's fork server, which forks workers from a process that ran no test
FORKSERVER = {"core.homography", "datasets.photos", "train.losses", "train.teacher"}
#: ... and every ros/ and tools/ module: their tests start DDS participants, which hang the same way in a
#: forked worker (ros.node: every sampled mutant a 'timeout', ros.tf: an equivalent mutant 'timeout'); with the
#: fork server the same mutants are killed by the DDS test (ros.node ~/reset) or survive (the equivalent)
FORKSERVER |= {k for k in MODULES if k.startswith(("ros.", "tools."))}

#: mutant name -> why no input can tell it from the original (excluded from the counts). Names
#: are mutmut's numbering of the source as it is: re-check them when the module changes.
_R = "fpc_ros.eval.repeatability."
_DTYPE = "dtype dropped on np.asarray/np.array: every caller's values become float64 in the next operation"
_ERRSTATE = "np.errstate argument changed: only silences or shows a warning, never a result"
_P = "fpc_ros.core.pose."
_S = "fpc_ros.core.stereo."
_K = "fpc_ros.core.keypoints."
_T = "fpc_ros.core.tracking."
_H = "fpc_ros.core.heatmap."
_M = "fpc_ros.eval.metrics."
_PR = "fpc_ros.ros.pairing.xǁStereoPairerǁ"
_CV = "fpc_ros.ros.convert."
_LM = "fpc_ros.core.landmarks.xǁLandmarkMapǁ"
_CVDTYPE = ("dtype dropped before OpenCV, which converts the points to double itself (float32 input measured: "
            "the identical pose)")
_CVSHAPE = "(N, 3) / (N, 2) instead of (N, 1, 3) / (N, 1, 2): OpenCV reads both layouts"
_NEG = "reshape(-2, ...): numpy takes any negative size as the unknown one"
EQUIVALENT: dict[str, str] = {
    **{f"{_R}x_warp_points__mutmut_{k}": _DTYPE for k in (7, 9, 22, 24)},
    f"{_R}x_warp_points__mutmut_11": "reshape(-2, 2): numpy takes any negative size as the unknown one",
    **{f"{_R}x_warp_points__mutmut_{k}": _ERRSTATE for k in (25, 26, 27, 28)},
    f"{_R}x_inside__mutmut_6": _ERRSTATE,
    f"{_R}x__nearest_dist__mutmut_14": "chunk size 2049 instead of 2048: the same minima",
    **{f"{_R}x__check_points__mutmut_{k}": _DTYPE for k in (3, 5)},
    **{f"{_R}x_image_corners__mutmut_{k}": _DTYPE for k in (4, 6)},
    **{f"{_R}x_corner_error__mutmut_{k}": _DTYPE for k in (5, 7)},
    **{f"{_R}x_homography_accuracy__mutmut_{k}": _DTYPE for k in (3, 5)},
    # pose.py
    f"{_P}x__T__mutmut_11": "cv2.Rodrigues reads a (3,) vector as it reads (3, 1)",
    **{f"{_P}x__T__mutmut_{k}": "rvec dtype: every caller passes float64 (OpenCV output, np.linalg.solve)"
       for k in (13, 15)},
    **{f"{_P}x__T__mutmut_{k}": "tvec dtype: assigned into a float64 array" for k in (24, 26)},
    f"{_P}x__rt__mutmut_10": "solvePnPRefineLM reads a (3,) tvec as it reads (3, 1)",
    **{f"{_P}x_estimate_pose__mutmut_{k}": "max(min_inliers, 5) = max(min_inliers, 4): PoseConfig enforces "
       "min_inliers >= 6" for k in (27, 33)},
    **{f"{_P}x_estimate_pose__mutmut_{k}": _CVSHAPE for k in (39, 54)},
    **{f"{_P}x_estimate_pose__mutmut_{k}": _CVDTYPE for k in (42, 44, 57, 59)},
    **{f"{_P}x_estimate_pose__mutmut_{k}": _NEG for k in (46, 61)},
    f"{_P}x_estimate_pose__mutmut_90": "(not ok and inl is None) or ...: solvePnPRansac returns no inlier "
                                       "array exactly when it returns not ok",
    **{f"{_P}x_estimate_pose__mutmut_{k}": "inl.reshape(None) / (-2): the (K, 1) index array sets the same "
       "mask entries" for k in (105, 107)},
    f"{_P}x_estimate_pose__mutmut_168": "rms of an empty mask: the fail right after discards it",
    f"{_P}x_estimate_pose__mutmut_190": "reason '' is the field's default",
    **{f"{_P}x_refine_pose__mutmut_{k}": _CVSHAPE for k in (8, 23)},
    **{f"{_P}x_refine_pose__mutmut_{k}": _CVDTYPE for k in (11, 13, 26, 28)},
    **{f"{_P}x_refine_pose__mutmut_{k}": _NEG for k in (15, 30)},
    **{f"{_P}x_pose_covariance__mutmut_{k}": _NEG for k in (29, 42)},
    f"{_P}x_pose_covariance__mutmut_54": "max(2 n - 6, 2) = max(2 n - 6, 1): n >= 4 there",
    **{f"{_P}x_pose_covariance__mutmut_{k}": "ray dtype: used only in a product with the float64 pose "
       "rotation" for k in (66, 68)},
    **{f"{_P}x_landmark_weights__mutmut_{k}": "sigma dtype: used only in a product with the float64 "
       "Jacobian" for k in (10, 12)},
    **{f"{_P}x_refine_pose_depth_weighted__mutmut_{k}": "points dtype: used only in products with the float64 "
       "pose" for k in (10, 12)},
    **{f"{_P}x_reprojection_residuals__mutmut_{k}": _ERRSTATE for k in (9, 10, 11, 12)},
    # stereo.py
    **{f"{_S}x__scan__mutmut_{k}": "sign <= 0 / sign < 1 for sign < 0: the scan direction is -1 or +1"
       for k in (16, 17, 133, 134, 144, 145)},
    f"{_S}x__scan__mutmut_131": "var <= 1e-2 for < 1e-2: the variance of integer window sums is 0 or about 1 "
                                "and more, never 1e-2",
    **{f"{_S}x__scan__mutmut_{k}": "the left bound of the leftward scan never binds for a keypoint inside the "
       "image (lo <= -d0 <= 0)" for k in (147, 149)},
    **{f"{_S}x_descriptor_match__mutmut_{k}": "an all-False mask: the matcher finds nothing and the same "
       "empty int64 / int64 / float64 arrays come back" for k in (14, 15)},
    **{f"{_S}x_descriptor_match__mutmut_{k}": "np.full with an int fill and no dtype is int64"
       for k in (34, 37, 70, 73)},
    f"{_S}x_descriptor_match__mutmut_39": "best -2 instead of -1 for 'none': only best >= 0 is read",
    f"{_S}x_descriptor_match__mutmut_54": "k=3 in knnMatch: only the first two neighbours are read",
    **{f"{_S}x_descriptor_match__mutmut_{k}": "back's fill is read only for trains of allowed pairs, which "
       "bf.match always sets" for k in (72, 74, 75)},
    f"{_S}x_match_descriptors__mutmut_1": "one side empty: descriptor_match returns no pairs and the gates "
                                          "an empty result, as the early return does",
    **{f"{_S}x_match_descriptors__mutmut_{k}": "astype(None) is float64" for k in (24, 44)},
    **{f"{_S}x_match_keypoints__mutmut_{k}": "astype(None) is float64" for k in (115, 134)},
    f"{_S}x_match_epipolar__mutmut_17": "a left keypoint at x = r has no right window inside the image at any "
                                        "disparity >= 1, so it never matched",
    **{f"{_S}x_{fn}__mutmut_{k}": "astype / asarray dtype None is float64 (every caller passes float64)"
       for fn, k in (("refine_disparity", 5), ("refine_disparity", 7), ("refine_disparity", 56),
                     ("refine_disparity", 152), ("refine_disparity", 154), ("match_epipolar", 314),
                     ("match_epipolar", 315), ("triangulate", 14), ("triangulate", 16), ("triangulate", 21),
                     ("triangulate", 27))},
    **{f"{_S}x_refine_disparity__mutmut_{k}": _NEG for k in (70, 169, 177)},
    **{f"{_S}x_{fn}__mutmut_{k}": "the squared norm of an integer P x P patch minus its mean is (sum of squared "
       "pairwise differences) / P^2: 48/49 or >= 94/49 near 1, never in [1, 1.000001]"
       for fn, k in (("refine_disparity", 86), ("refine_disparity", 94), ("refine_disparity", 193),
                     )},
    f"{_S}x_refine_disparity__mutmut_217": "den is (integer gradient differences) / P^2: 0 or >= 48/49, never "
                                           "exactly 1e-9",
    f"{_S}x_refine_disparity__mutmut_242": "<= 1e-3 for < 1e-3 in the early stop: a step of exactly 1e-3 px",
    **{f"{_S}x_match_epipolar__mutmut_{k}": _ERRSTATE for k in (159, 160, 161, 162)},
    **{f"{_S}x_match_epipolar__mutmut_{k}": "s0 is the maximum: the parabola and equiangular vertices lie in "
       "[-0.5, 0.5] already, the clip never acts" for k in (216, 217, 222, 223)},
    **{f"{_S}x_match_epipolar__mutmut_{k}": "a neighbour index clip that never acts on a kept row (1 <= best <= "
       "D - 2), or reads the same score" for k in (137, 138, 145, 146, 149, 156)},
    **{f"{_S}x_match_epipolar__mutmut_{k}": "the left image's bottom padding, border type and fill: only windows "
       "masked as outside the image read the padding" for k in (234, 237, 238, 245, 246)},
    **{f"{_S}x_match_epipolar__mutmut_{k}": "the right image's bottom padding, border type and fill: only windows "
       "masked as outside the image read the padding" for k in (55, 58, 59, 66, 67)},
    **{f"{_S}x_match_epipolar__mutmut_{k}": "xr of a kept match is in [r, w - r - 2] (the forward scan masked "
       "windows outside the image, the disparity is >= 1): the test and the clip never act"
       for k in (248, 250, 251, 272, 273, 277, 278, 279)},
    f"{_S}x_match_epipolar__mutmut_293": "None written into a bool array is False",
    f"{_S}x__refined__mutmut_1": "no matches to refine: refine_disparity returns none either",
    # keypoints.py
    **{f"{_K}x__quadratic_offsets__mutmut_{k}": "a clip bound never reached: xs - 1 <= w - 2 and xs + 1 >= 1 "
       "(same for y)" for k in (5, 12, 13, 15, 22, 28, 35, 36, 38, 45)},
    **{f"{_K}x__quadratic_offsets__mutmut_{k}": _ERRSTATE for k in (63, 64, 65, 66)},
    **{f"{_K}x__greedy_top__mutmut_{k}": "another candidate pool size: greedy over the strongest m takes the same "
       "first points for any m once it takes k (the function's invariant), and the caller keeps the k strongest"
       for k in (6, 9, 18, 42, 44, 51)},
    **{f"{_K}x__greedy_top__mutmut_{k}": "the visiting order as float64: only compared" for k in (22, 24)},
    f"{_K}x_detect_keypoints__mutmut_20": "nan_to_num's default nan is 0.0",
    **{f"{_K}x_detect_keypoints__mutmut_{k}": "the quantile's overwrite_input flag only decides whether its own "
       "sample copy is partitioned in place" for k in (56, 59, 60)},
    f"{_K}x_detect_keypoints__mutmut_81": "getStructuringElement(None): OpenCV reads it as 0, MORPH_RECT",
    **{f"{_K}x_detect_keypoints__mutmut_{k}": "None written into a bool array is False" for k in (91, 93, 96, 98)},
    **{f"{_K}x_detect_keypoints__mutmut_{k}": "greedy at radius 0 or 1 blocks nothing between distinct pixels: "
       "running it or not keeps the same points" for k in (103, 104)},
    f"{_K}x_detect_keypoints__mutmut_120": "argpartition of exactly k candidates selects them all",
    **{f"{_K}x_greedy_select__mutmut_{k}": "another grid (bigger cells, shifted or / instead of // on pixel "
       "coordinates >= 0, bigger table, another cell key or slot numbering, mirrored neighbour offsets): every "
       "point within the radius is still among the 3x3 cells, and d2 decides" for k in
       (15, 19, 20, 24, 25, 29, 32, 34, 35, 38, 40, 48, 55, 60, 77, 78)},
    **{f"{_K}x_greedy_select__mutmut_{k}": "empty table slots as -2, +1 or int64 by default: masked by nb >= 0, "
       "or a duplicate of a real point that d2 filters" for k in (64, 67, 69)},
    f"{_K}x_greedy_select__mutmut_74": "concatenate(axis=None): every point becomes everyone's candidate, d2 "
                                       "still decides",
    **{f"{_K}x_greedy_select__mutmut_{k}": "astype(None) is float64" for k in (102, 106)},
    f"{_K}x_greedy_select__mutmut_118": "order <= instead of <: orders are distinct (documented) and self is "
                                        "excluded",
    # tracking.py
    **{f"{_T}x_{fn}__mutmut_{k}": "astype(None) is float64" for fn, k in (
        ("associate_proximity", 28),
        ("associate_proximity", 29), ("pair_distances", 11), ("pair_distances", 26), ("refine_klt", 3),
        ("refine_klt", 69))},
    **{f"{_T}x_associate_descriptors__mutmut_{k}": "kbest's fill is read only for keypoints of pairs, which are "
       "all set; np.full with an int fill is int64" for k in (100, 102, 103, 104, 105)},
    f"{_T}x_associate_proximity__mutmut_59": "return instead of break when no pair is mutual: unreachable, the "
                                             "closest remaining pair is always mutual",
    **{f"{_T}x_nearest_within__mutmut_{k}": "np.full with an int fill is int64" for k in (4, 7)},
    **{f"{_T}x_pair_distances__mutmut_{k}": "astype's copy flag: the same values" for k in (17, 19, 20, 22, 24, 25)},
    **{f"{_T}x_project__mutmut_{k}": _ERRSTATE for k in (9, 10, 11, 12)},
    **{f"{_T}x_refine_klt__mutmut_{k}": "(N, 2) instead of (N, 1, 2), or reshape(-2, ...): OpenCV and numpy read "
       "both" for k in (28, 32, 40, 44, 75, 82)},
    f"{_T}x_pairs_within__mutmut_14": "M = None: M only guards the empty case, which then finds no pair and "
                                      "returns the same empty arrays",
    **{f"{_T}x_pairs_within__mutmut_{k}": "another grid (bigger, mirrored offsets): every point within the "
       "radius is still in the 3x3 cells" for k in (43, 46, 67)},
    **{f"{_T}x_pairs_within__mutmut_{k}": "a non-finite query's placeholder position: the finite-query mask "
       "drops it" for k in (68, 69)},
    **{f"{_T}x_pairs_within__mutmut_{k}": "one more cell column or row searched: its points are more than r "
       "away and the hit mask drops them" for k in (90, 97, 107, 108)},
    **{f"{_T}x_pairs_within__mutmut_{k}": "the grid's first and last column and its first row are always empty "
       "(lo = min - r): excluding them changes nothing" for k in (91, 99, 112, 113, 116)},
    **{f"{_T}x_pairs_within__mutmut_{k}": "the prefix-table / binary-search branch choice: both give the same "
       "pairs in the same order (a test runs both)" for k in (122, 123, 124)},
    f"{_T}x_pairs_within__mutmut_152": "searchsorted's default side is 'left'",
    # heatmap.py
    **{f"{_H}x_network_input__mutmut_{k}": "copyMakeBorder reads a None border as 0" for k in (10, 12)},
    f"{_H}x_scale_for_network__mutmut_4": "shape[:3] of a 2-D image is its shape",
    f"{_H}x_scale_for_network__mutmut_26": "input_scale >= 1 instead of > 1: 1.0 has returned before",
    f"{_H}xǁOnnxHeatmapModelǁlogits__mutmut_5": "session.run(None): all outputs, and the constructor checked that "
                                              "the first is 'heatmap'",
    # metrics.py
    **{f"{_M}x__relative__mutmut_{k}": "out[3, 3] is never read (only the rotation and translation blocks)"
       for k in (33, 36)},
    **{f"{_M}x_{fn}__mutmut_{k}": "dtype None: float64 (or int64 for integer stamps) all the same, and Trajectory "
       "converts" for fn, k in (("align_umeyama", 4), ("align_umeyama", 6), ("align_umeyama", 9),
                                ("align_umeyama", 11), ("read_kitti_poses", 36), ("read_kitti_poses", 38),
                                ("read_kitti_poses", 41), ("read_kitti_poses", 43), ("read_tum", 58),
                                ("read_tum", 60), ("rotation_angle_rad", 3), ("rotation_angle_rad", 5))},
    f"{_M}x_align_umeyama__mutmut_29": "yc = y + my: yc enters only yc^T xc, and sum(xc) = 0 cancels the 2 my",
    f"{_M}x_align_umeyama__mutmut_42": "finfo(None) is float64's, d's dtype",
    **{f"{_M}x_align_umeyama__mutmut_{k}": "the determinants of u and vt are +-1: / has the sign of *, and the "
       "product is never 0" for k in (49, 52)},
    **{f"{_M}x_associate__mutmut_{k}": "one ground-truth stamp: clip(k, 1, 0) and the left-neighbour test both "
       "land on index 0 (or -1, the same pose)" for k in (12, 26, 32)},
    f"{_M}x_associate__mutmut_14": "k = 0 before the first stamp: its left neighbour (the last stamp) is never "
                                   "closer",
    **{f"{_M}x_{fn}__mutmut_{k}": "[:4] or [:5] past the end of a 4x4 / 3x4 slice is the same slice" for fn, k in
       (("kitti_devkit", 20), ("rpe_pairs", 37), ("read_kitti_poses", 23), ("write_kitti_poses", 5),
        ("write_tum", 8), ("write_tum", 9), ("write_tum", 11))},
    **{f"{_M}x_{fn}__mutmut_{k}": _NEG for fn, k in (("rotation_angle_rad", 14), ("write_kitti_poses", 7))},
    f"{_M}x_rotation_angle_rad__mutmut_23": "dividing by d = +-1 is multiplying by it",
    **{f"{_M}x_rotation_angle_rad__mutmut_{k}": "the 'large' formula is used only where tr <= 0, where 3 - tr >= 3: "
       "its clip bound is never reached" for k in (79, 85)},
    f"{_M}x_rotation_angle_rad__mutmut_102": "at tr = 0 both formulas give 2 pi / 3",
    # core/landmarks.py
    **{f"{_LM}{fn}__mutmut_{k}": "dtype dropped where numpy's default is the same: np.arange / np.full of Python "
       "ints give int64, np.array of Python int ids gives int64, astype(None) gives float64"
       for fn, k in (("add", 7), ("add", 10), ("add", 15), ("add", 33), ("add", 36), ("window", 66), ("window", 69),
                     ("window", 94), ("window", 96))},
    **{f"{_LM}observe__mutmut_{k}": "the 'seen' mask as float zeros: seen[rows] = True stores 1.0 and np.where "
       "reads 1.0 / 0.0 as True / False, the same selection" for k in (3, 5)},
    # ros/pairing.py
    f"{_PR}push__mutmut_32": "'>=' for '>' when updating the last stamp seen: an equal stamp returned as a "
                             "duplicate before this line, so the assignment only repeats the same value",
    **{f"{_PR}push__mutmut_{k}": "the re-sort of the pending items runs when one item is pending or when they are "
       "already in order: sorting a sorted (or single-item) OrderedDict leaves it as it was" for k in (53, 54, 58)},
    f"{_PR}push__mutmut_64": "popitem(last=None): None is false, the same oldest-first pop as last=False",
    "fpc_ros.core.geometry.x_interpolate_poses__mutmut_79": "T[i + 1][:4, :3] for [:3, :3]: quat_from_R reads "
        "only the first three rows' entries and np.trace of the (4, 3) block is the same sum",
    **{f"fpc_ros.datasets.bag.x_camera_info_msg__mutmut_{k}": "np.array(cam.D / R / P) without dtype: "
       "CameraCalibration holds them as float64 already" for k in (44, 55, 63)},
    "fpc_ros.datasets.bag.x_stamp_notes__mutmut_56": "med >= 0 for med > 0: the gaps between unique stamps are > 0, "
        "so the median is 0 only when there is no gap, and there is no jump to find then",
    "fpc_ros.datasets.bag.x_read_bag_sequence__mutmut_33": "the bag path None for the ground-truth topic's "
        "connections: _conns reads it only in the 'topic not found' error, which required=False never raises",
    "fpc_ros.datasets.bag.x_read_bag_sequence__mutmut_163": "gt_s without dtype: Trajectory stores its stamps as "
        "int64 (np.asarray(dtype=np.int64)) whatever the list gives, an empty one included",
    "fpc_ros.datasets.euroc.x_write_euroc__mutmut_81": "astype(None) is float64",
    "fpc_ros.datasets.euroc.x__check_camera__mutmut_5": "K's dtype=float dropped: K is only compared with 0 and 1 "
        "and its shape read, the same for integer entries",
    "fpc_ros.datasets.euroc.x__sensor_yaml__mutmut_6": "T_body_cam's dtype=float dropped: each entry is written as "
        "repr(float(x))",
    "fpc_ros.datasets.euroc.x__construct_any__mutmut_2": "construct_mapping(deep=None) for deep=True: PyYAML fills the "
        "tagged matrix's nested list before yaml.load returns, so the mapping read after it holds the same data "
        "(test_opencv_matrix_tags_are_read passes with it)",
    "fpc_ros.datasets.euroc.x_poses_at__mutmut_5": "the query stamps' dtype=int64 dropped: read_euroc, the only "
        "caller, passes an int64 array",
    "fpc_ros.datasets.euroc.x_read_groundtruth_csv__mutmut_51": "np.array of Python int stamps without dtype is "
        "int64: parse_int refused every value outside the int64 range",
    "fpc_ros.datasets.euroc.x__sensor_yaml__mutmut_8": _NEG,
    "fpc_ros.datasets.euroc.x_poses_at__mutmut_53": "np.minimum(j, len + 1) for np.minimum(j, len - 1): the clip "
        "already holds j <= len - 1 for two rows or more; for one row j = 1 but lo and hi are that row, so the "
        "nearer-side test is true and near is j - 1 = 0 either way",
    "fpc_ros.datasets.euroc.x_euroc_cameras_from_calib__mutmut_11": "T_right_left's dtype=float dropped: its "
        "inverse is multiplied into T_b0, float64 from the line before, so T_b1 is float64 with the same values",
    "fpc_ros.datasets.euroc.x_read_image_csv__mutmut_38": "the stamps' dtype=int64 dropped: check_increasing "
        "converts them to int64 itself (parse_int refused every value outside the int64 range)",
    "fpc_ros.datasets.mcap_safe.x__summary_writer__mutmut_25": "the summary writer's empty pending chunk's end time: "
        "McapWriter.close writes a pending chunk only when its buffer holds bytes, and this one never does",
    "fpc_ros.datasets.euroc.x__sensor_yaml__mutmut_23": "K's dtype=float dropped: each entry is written as "
        "repr(float(x))",
    "fpc_ros.datasets.euroc.x_poses_at__mutmut_25": "the clip's upper bound max(len - 1, 2) for max(len - 1, 1): it "
        "differs only for two ground-truth rows, where j = 2 comes only for a query after the last row; lo and hi "
        "are then both the last row, the nearest row the original finds",
    "fpc_ros.datasets.euroc.x_euroc_calibration__mutmut_20": "the distortion model 'plumb_bob' dropped: it is "
        "StereoCalibration.from_raw's default",
    "fpc_ros.datasets.euroc.x_write_euroc__mutmut_83": "np.gradient's sample times shifted by a constant (stamps minus "
        "the second stamp, not the first): only their differences enter the velocities",
    "fpc_ros.datasets.bag.x_read_bag_sequence__mutmut_181": _NEG,
    "fpc_ros.datasets.kitti.x_read_kitti_poses__mutmut_41": _NEG,
    **{f"fpc_ros.datasets.world.xǁSceneBuilderǁbuild__mutmut_{k}": "is_tri's dtype=bool dropped: the column holds "
       "Python bools (quad's False, triangle's True), which np.array stores as bool" for k in (43, 45)},
    "fpc_ros.datasets.world.xǁSceneBuilderǁbuild__mutmut_63": "uvb's dtype=float dropped: quad's rows are tuples of "
        "Python floats, triangle's float64 arrays (a difference with the float64 uv0)",
    "fpc_ros.datasets.world.xǁSceneBuilderǁ__init____mutmut_9": "light_dir's dtype=float dropped: the next line "
        "divides it by its norm into a new float64 array",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_165": _ERRSTATE,
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_156": "np.full with an int fill and no dtype is int64, "
        "which is np.intp on the 64-bit platforms the renderer runs on",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_220": "t >= NEAR_M for t > NEAR_M on a sub-ray: differs only "
        "for a sub-ray whose float32 depth is float32(0.05) to the last bit, on a surface that a pixel centre in its "
        "3 x 3 neighbourhood hit in front of the near plane (a bound of measure zero, like the others listed)",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_146": "the sub-rays' nearest depth as float64: it starts at "
        "max_range_m and takes only float32 depths t, so every t < best test decides the same (the pixel's depth "
        "stays the centre ray's)",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_224": "b > -EPS_BARY for b >= -EPS_BARY on a sub-ray: differs "
        "only for a sub-ray whose float32 barycentric b equals float32(-2e-5) to the last bit (a tolerance bound of "
        "measure zero)",
    "fpc_ros.datasets.raycast.xǁRayGridǁ__init____mutmut_183": _NEG,
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_153": "np.full with an int fill and dtype None is int64, "
        "which is np.intp on the 64-bit platforms the renderer runs on",
    "fpc_ros.datasets.raycast.x__normalised__mutmut_29": _CVSHAPE,
    "fpc_ros.datasets.raycast.x_render_view__mutmut_37": "distance - radius <= max_range_m for <: differs only for a "
        "primitive whose bounding sphere touches the range exactly (a float bound of measure zero), and the far "
        "clip plane hides what lies beyond anyway",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_145": "one more layer bound past the last rank: an empty layer, "
        "skipped",
    "fpc_ros.datasets.raycast.xǁRayGridǁ__init____mutmut_11": "astype(None) is float64",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_158": "best_k's 'no hit' fill -2 for -1: only best_k >= 0 "
        "is read",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_183": "an eleventh plane column taken into c: only c[0] to "
        "c[9] are read",
    "fpc_ros.datasets.raycast.x__normalised__mutmut_40": _NEG,
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_110": "no de-duplication of a pixel's candidates: a "
        "primitive tested twice meets its own depth, and the nearest-hit update is strict (t < best), so the "
        "repeat changes nothing; only slower",
    "fpc_ros.datasets.raycast.x__clip_near__mutmut_11": "q[2] > NEAR_M for >= NEAR_M: differs only for a vertex "
        "exactly on the near plane, whose clip point is then that vertex, listed once more (or once less): the "
        "same polygon, whose padded corners (_project repeats the last) give the same bounds and pairs",
    "fpc_ros.datasets.raycast.x__pairs__mutmut_84": "the bounding-box prefilter's x test strict (< for <=): drops "
        "only a primitive whose box ends exactly at a tile's first column bound, which no ray centre inside the "
        "tile reaches (a tolerance bound of measure zero); the per-ray tests decide every hit",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_236": "t >= NEAR_M for t > NEAR_M: differs only for a hit at "
        "exactly the near plane's depth (a tolerance bound of measure zero)",
    "fpc_ros.datasets.raycast.x__antialias_edges__mutmut_163": _ERRSTATE,
    "fpc_ros.datasets.raycast.x__pairs__mutmut_78": "a weaker bounding-box prefilter (the x and y overlaps joined by "
        "| instead of &): more (primitive, tile) pairs reach the z-buffer, whose per-ray tests decide every hit; "
        "the same images, only slower (as _pairs 79)",
    "fpc_ros.datasets.raycast.x__project__mutmut_29": "pf[..., 2:4] of a last axis of length 3 is pf[..., 2:3]",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_160": "np.full with the int fill -1 and no dtype is int64, "
        "which is intp here",
    "fpc_ros.datasets.raycast.x__sky__mutmut_49": "the sky's v from 1.5 - el / pi for 0.5 - el / pi: one texture "
        "size further, and TextureBank.sample wraps u and v by the size, so the same texel but for the float32 "
        "rounding of a coordinate near 1.5 sizes (a few 1e-5 texel)",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_115": "the unculled (primitive, tile) pairs from meshgrid's "
        "'xy' order instead of 'ij': the same pairs, and within each tile the primitives in ascending index in "
        "both orders, which the stable lexsort by (tile, nearest depth) keeps for equal depths: the same sorted "
        "pairs",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_253": "a < 1 + EPS_BARY for a <= 1 + EPS_BARY on a "
        "parallelogram: differs only for a ray whose float32 barycentric a equals float32(1 + 2e-5) to the last bit "
        "(a tolerance bound of measure zero)",
    "fpc_ros.datasets.raycast.x__pairs__mutmut_79": "a weaker bounding-box prefilter (x overlap by | instead of &): "
        "more (primitive, tile) pairs reach the z-buffer, whose per-ray tests decide every hit; the same images, "
        "only slower (as cull=False)",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_135": "argsort of the ranks without kind='stable': within one "
        "rank each tile appears once (a layer is conflict-free), so the order of the pairs inside a layer changes "
        "nothing",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_271": "tile_zmax as the layer's maximum depth instead of each "
        "tile's: a larger bound only skips fewer hidden primitives; the per-ray tests decide the hits",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_279": "the shaded values' buffer as float64: _shade and _sky "
        "return float32, the buffer holds them exactly and they go into the float32 image",
    "fpc_ros.datasets.raycast.x__pairs__mutmut_58": "the winding test area2 >= 1 for >= 0: _pairs gets only polygons "
        "that face the camera (render_view culls the others), and a front-facing polygon in front of the camera "
        "winds with area2 < 0 in normalised coordinates (clipping keeps the winding), where both give -1",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_192": "cull=False also skips a primitive whose nearest depth is "
        "behind every ray of the tile: such a primitive wins no ray (its t >= zmin >= the depth drawn), so the "
        "brute-force images stay the same (the skip is the culled path's own)",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_254": "b < 1 + EPS_BARY for b <= 1 + EPS_BARY on a parallelogram: "
        "differs only for a ray whose float32 barycentric b equals float32(1 + 2e-5) to the last bit (a tolerance "
        "bound of measure zero)",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_347": "the sky's group -2 for -1: every Scene's groups are >= 0 "
        "(SceneBuilder numbers them from 0, Scene's default is arange), so the sky differs from every surface either "
        "way",
    "fpc_ros.datasets.raycast.x__sky__mutmut_6": "the black sky's dtype=float32 dropped: both callers store it "
        "into float32 arrays (val[~h], val[sky])",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_16": "the camera centre's dtype=float64 dropped: every caller "
        "passes float64 poses (the renderer's path, the tests' make_T / np.eye)",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_2": "cull=False by default: the brute-force path renders the "
        "same images (it is the reference the culling is tested against), only slower",
    "fpc_ros.datasets.raycast.x_render_view__mutmut_156": "the z-buffer's dtype=float32 dropped: it starts at "
        "max_range_m and takes only float32 hit depths t, so every t < z test decides the same, and the depth image "
        "is float32",
    "fpc_ros.datasets.scenes.x_make_road__mutmut_43": "the turn's sign: dividing by rng.choice([-1, 1]) is "
        "multiplying by it",
    "fpc_ros.datasets.scenes.xǁDronePathǁT_world_cam__mutmut_6": "t's dtype=float dropped: t enters only products "
        "with the float64 path terms (an integer time gives the same poses)",
    "fpc_ros.datasets.synthetic.xǁSyntheticConfigǁ__post_init____mutmut_54": "ts & (ts - 2) for ts & (ts - 1): odd "
        "ts shares bit 0 with ts - 2, and for even ts = 2 m it is 2 (m & (m - 1)), zero exactly when ts is a power "
        "of two",
    "fpc_ros.datasets.synthetic.xǁSyntheticRendererǁposes_at__mutmut_6": "the stamps' dtype=int64 dropped: every "
        "caller passes int64 stamps (the renderer's, write_sequence's ground-truth grid)",
    "fpc_ros.datasets.synthetic.xǁSyntheticRendererǁrender__mutmut_41": "rng.uniform(-1) for uniform(-1, 1): "
        "numpy's default high is 1.0",
    "fpc_ros.datasets.textures.x_add_windows__mutmut_164": "rng.random() <= 0.7 for < 0.7: a draw of exactly 0.7 "
        "(probability 2^-53 per window)",
    "fpc_ros.datasets.textures.x_add_blobs__mutmut_24": "int(min(a, s / 2 - 1)) for int(min(a, s // 2 - 1)), a > 0, "
        "s >= 2: s / 2 - 1 is at most 0.5 above s // 2 - 1, which int() drops",
    "fpc_ros.datasets.kitti.x_write_kitti__mutmut_88": "np.array of the Python int stamps without dtype is int64, "
        "and array_equal compares values",
    "fpc_ros.core.relocalise.x_scaled_patch_ncc__mutmut_176": _ERRSTATE,
    "fpc_ros.core.relocalise.x_agree__mutmut_4": "j from 0 for i + 1: the pairs added compare a pose with itself "
                                                 "(distance 0, agrees) or repeat a pair in the other order",
    "fpc_ros.core.relocalise.x_voted_candidates__mutmut_33": "np.asarray without float64: project() computes in "
                                                             "float64 for any numeric landmark array",
    "fpc_ros.core.relocalise.x_scaled_patch_ncc__mutmut_48": "scale >= 0 for > 0: a scale of 0 samples one pixel "
        "over the whole patch, which is flat, and a flat patch is NaN by the den test",
    "fpc_ros.core.relocalise.x_scaled_patch_ncc__mutmut_29": "the scales' float64 dropped: an integer, bool or "
        "float32 scale becomes float64 in np.where(ok, s, 1.0) and in its product with the float64 grid, the same "
        "sampling positions (the caller passes float64 depth ratios)",
    "fpc_ros.core.relocalise.x_shift_votes__mutmut_361": _NEG,
    "fpc_ros.tools.bench_delivery.x_run_receiver__mutmut_39": "print('READY') without flush=True: measure() starts "
        "the receiver with PYTHONUNBUFFERED=1 (_plain_env), so the line is written at once either way",
    **{f"fpc_ros.tools.bench_delivery.x_{fn}__mutmut_{k}": "a print's flush=True left out or False: measure() "
       "starts both processes with PYTHONUNBUFFERED=1 (_plain_env), and waits for the driver's exit"
       for fn, k in (("run_receiver", 40), ("run_driver", 71), ("run_driver", 69), ("run_driver", 111),
                     ("run_receiver", 51), ("run_receiver", 55))},
    "fpc_ros.tools.replay.xǁPlayerǁ__init____mutmut_112": "the answer subscription raw=False: _on_ack only counts "
        "the message, deserialised or as bytes",
    "fpc_ros.tools.bench_delivery.x_run_driver__mutmut_26": "the images' seed 1 for 0: other random images, the same "
        "in every run",
    "fpc_ros.tools.evaluate.x_run_live__mutmut_101": "trajectory_topic='/odom' left out: it is RecordOptions' "
        "default",
    "fpc_ros.tools.evaluate.x_run_live__mutmut_85": "nodes = [...] for nodes += [...]: nodes is the empty list "
        "just before",
    "fpc_ros.tools.evaluate.x_run_live__mutmut_121": "the spin thread's first discovery at monotonic 1.0 for 0.0: "
        "time.monotonic() counts from the machine's boot, past 1.0 but in its first second",
    "fpc_ros.tools.evaluate.x_run_live__mutmut_55": "rclpy.init's signal_handler_options None for NO: rclpy takes NO "
        "for a context other than the default one, and run_live inits its own",
    "fpc_ros.core.relocalise.x_scaled_patch_ncc__mutmut_27": "the scales' dtype None: as mutant 29 (float64 dropped)",
    "fpc_ros.core.relocalise.x_scaled_patch_ncc__mutmut_53": "the patch offsets' dtype None (int64): multiplied by the "
        "float64 scales and added to float64 positions, the same float64 grid",
    "fpc_ros.train.teacher.x_make_labels__mutmut_48": "np.array of Python int offsets with dtype None is int64",
    "fpc_ros.core.geometry.xǁTrajectoryǁ__post_init____mutmut_8": _NEG,
    "fpc_ros.core.geometry.x_interpolate_poses__mutmut_40": "clip(idx, 0, None): searchsorted(side='right') - 1 "
        "is at most N - 1 already",
    "fpc_ros.core.geometry.x_interpolate_poses__mutmut_54": "i == N + 1 (never) for i == N - 1: i is N - 1 only "
        "for a query at the last stamp (later ones are refused), which s == stamps_ns[i] catches",
    "fpc_ros.core.geometry.x_interpolate_poses__mutmut_75": "T[i][:3, :4] for [:3, :3]: quat_from_R reads only "
        "the 3x3 part's entries",
    "fpc_ros.core.geometry.x_make_T__mutmut_12": "t's dtype dropped: assigned into the float64 T",
    "fpc_ros.core.geometry.x_quat_from_R__mutmut_3": "R's dtype dropped: the trace, sqrt and divisions give float64 "
        "for any numeric R",
    # core/bundle.py
    **{f"fpc_ros.core.bundle.{f}__mutmut_{k}": _NEG
       for f, k in (("x__reduced_system", 66), ("xǁBundleProblemǁ__post_init__", 54),
                    ("xǁBundleProblemǁ__post_init__", 68), ("x__normal_equations", 125),
                    ("xǁBundleProblemǁ__post_init__", 49))},
    "fpc_ros.core.bundle.x__evaluate__mutmut_21": "an invalid observation's stand-in point (0, 1, 1) for (0, 0, 1): "
        "its residual is zeroed and its weight is 0, so its Jacobian rows are multiplied by sqrt(0)",
    "fpc_ros.core.bundle.x__sum_by__mutmut_12": "reduceat's axis=0 left out: its default is 0",
    "fpc_ros.core.bundle.x__gram__mutmut_1": "chunk 193 for 192: the same sum over other column blocks (only the "
        "rounding of the order differs)",
    "fpc_ros.core.bundle.xǁ_Layoutǁ__init____mutmut_13": "held poses marked -2 for -1: every read of f tests f >= 0 or "
        "takes only the observations that pass it (pose_ok, _segments, both)",
    "fpc_ros.core.bundle.x__gram__mutmut_13": "k == 1 for k == 0: k = 3 P (points times their 3 columns) is never 1",
    "fpc_ros.core.bundle.x__measure_offset__mutmut_10": "n_offset=2 for 1: _Layout's nc is read only for its "
        "truth (_normal_equations' 'if lay.nc'), one offset column either way",
    **{f"fpc_ros.core.bundle.xǁ_Layoutǁ_segments__mutmut_{k}": "the empty starts' dtype dropped (24) or [0] for an "
       "empty s (14): _sum_by reads starts only when order (as long as s) is not empty" for k in (14, 24)},
    "fpc_ros.core.bundle.x__reduced_system__mutmut_88": "ucc / (1 + lam) for ucc * (1 + lam): the offset's row "
        "(extra) comes only from _measure_offset, at lam = 0",
    # core/covariance.py
    "fpc_ros.core.covariance.xǁDriftCovarianceǁ_common__mutmut_70": "px[0, 2] = p[2] for p[1]: the skew's third "
        "column meets D's zero (no turn about the view axis) and drops out of px D px^T",
    **{f"fpc_ros.core.covariance.xǁDriftCovarianceǁreset__mutmut_{k}": "_T_origin / _S_anchor / _prev given another "
       "start value: the first update sets all three before any read (it returns at once while _T_anchor is None)"
       for k in (1, 3, 5, 6, 7)},
    **{f"fpc_ros.core.covariance.xǁDriftCovarianceǁreset__mutmut_{k}": "_S_chain another start value (None, (7, 6), "
       "(6, 7)): only update reads it, and its first call sets it to zeros((6, 6)) before any read" for k in (8, 10, 11)},
    "fpc_ros.core.covariance.xǁDriftCovarianceǁupdate__mutmut_73": "moved=None for False: _common only tests it "
        "for truth",
    "fpc_ros.core.covariance.x_offset_scale_sensitivity__mutmut_11": _NEG,
    "fpc_ros.core.covariance.xǁDriftCovarianceǁ_common__mutmut_74": "px[1, 2] = -p[1] for -p[0]: as 70, the "
        "skew's third column meets D's zero",
    **{f"fpc_ros.core.covariance.xǁDriftCovarianceǁupdate__mutmut_{k}": why for k, why in (
        (72, "scale_per_px None for NaN on a lost frame: _common reads it only when moved, False there"),
        (79, "moved True for False on a lost frame: the scale_per_px it passes is NaN, and _common adds only a "
             "finite one"))},
    **{f"fpc_ros.core.covariance.x_position_nees__mutmut_{k}": "p_true's dtype dropped: subtracted from T_est's "
       "position, float64 in every caller (eval.nees, eval.gaps), any numeric p_true gives the same float64 error"
       for k in (12, 14)},
    **{f"fpc_ros.core.covariance.xǁDriftCovarianceǁ_common__mutmut_{k}": why for k, why in (
        (49, "= for += on the offset's term: out is all zeros before it"),
        (73, "px[1, 2] = +p[0] for -p[0]: as 70, the skew's third column meets D's zero"),
        (78, "px[2, 2] = 1 for 0: as 70, the skew's third column meets D's zero"))},
    "fpc_ros.core.covariance.x_adjoint__mutmut_4": "t = T[:4, 3] for T[:3, 3]: the skew matrix reads only t[0], t[1], "
        "t[2]",
    **{f"fpc_ros.core.covariance.x_offset_scale_sensitivity__mutmut_{k}": "fx * 2 or fx ** 3 for fx ** 2 in w: a "
       "factor common to every landmark's weight (> 0 for the calibration's fx > 0), it cancels in the weighted mean"
       for k in (34, 35)},
    **{f"fpc_ros.core.covariance.x_frame_inputs__mutmut_{k}": why for k, why in (
        (7, "landmarks' dtype dropped (None): as 9"),
        (11, _NEG),
        (16, "R_rect_raw's dtype dropped: multiplied with the float64 X, numpy promotes it to float64 first"),
        (18, "R_rect_raw's dtype dropped: as 16"),
        (21, "K_rect's dtype dropped: only float(K[0, 0]) is read"),
        (23, "K_rect's dtype dropped: as 21"))},
    "fpc_ros.core.covariance.x_frame_inputs__mutmut_9": "landmarks' dtype dropped: offset_scale_sensitivity and "
        "the product with R_rect_raw read them as float64",
    # core/calibration.py
    **{f"fpc_ros.core.calibration.{f}__mutmut_{k}": _NEG
       for f, k in (("xǁStereoCalibrationǁfrom_raw", 34), ("xǁStereoCalibrationǁfrom_raw", 42),
                    ("xǁCameraCalibrationǁ__post_init__", 63), ("x__fold_pixel", 76))},
    "fpc_ros.core.calibration.x_check_camera_plausible__mutmut_1": "P[:, :4] for P[:, :3]: the check reads only "
        "[0, 0], [1, 1], [0, 2] and [1, 2], the same in both",
    "fpc_ros.core.calibration.xǁStereoCalibrationǁfrom_raw__mutmut_51": "t (3,) for (3, 1): cv2.stereoRectify reads "
        "both layouts",
    **{f"fpc_ros.core.calibration.xǁStereoCalibrationǁfrom_raw__mutmut_{k}": "stereoRectify's flags left at its "
       "default, which is CALIB_ZERO_DISPARITY" for k in (131, 140)},
    **{f"fpc_ros.core.calibration.xǁStereoCalibrationǁfrom_raw__mutmut_{k}": "fisheye.stereoRectify's balance / "
       "fov_scale None or left out: its defaults, 0 and 1, the values given (the same R1, R2, P1, P2 measured)"
       for k in (97, 98, 107, 108)},
    **{f"fpc_ros.core.calibration.{f}__mutmut_{k}": "D (4,) for (4, 1): OpenCV's fisheye functions read both "
       "(the same output measured)" for f, k in (("xǁStereoCalibrationǁfrom_raw", 112),
                                                ("xǁStereoCalibrationǁfrom_raw", 118),
                                                ("xǁStereoCalibrationǁrectification_maps", 19),
                                                ("x__undistorted_focal", 16), ("x__fold_pixel", 100))},
    **{f"fpc_ros.core.calibration.xǁStereoCalibrationǁrectification_maps__mutmut_{k}": "P (3, 4) for P[:, :3] as "
       "the new camera matrix: initUndistortRectifyMap reads its 3x3 part (the same maps measured)" for k in (22, 36)},
    **{f"fpc_ros.core.calibration.x__undistorted_focal__mutmut_{k}": why for k, why in (
        (6, "R None for np.eye(3): the function's default rotation is the identity (the same matrix measured)"),
        (7, "balance None: its default, 0, the value given"), (12, "balance left out: its default, 0, the value given"),
        (28, "alpha None: read as 0, the value given (the same matrix measured)"))},
    **{f"fpc_ros.core.calibration.x__fold_pixel__mutmut_{k}": why for k, why in (
        (12, _DTYPE), (14, _DTYPE),
        (133, "px + c for px - c in the outward distance: a constant per ray, which np.diff removes"),
        (134, "the ray's unit direction scaled by a positive number per ray: the outward distance's differences keep "
              "their signs"), (140, "as 134: the normaliser changed by a positive factor per ray"),
        (144, "as 134: the normaliser changed by a positive factor per ray"),
        (161, "ax < 0 for ax <= 0: they differ at ax = 0 only, where every sample's ellipse test divides by 0 (inf "
              "or nan) and none is inside: None all the same"), (163, "as 161, for ay"))},
    "fpc_ros.core.fileio.x_check_output_dir__mutmut_13": "the second 'exists and is not a folder': unreachable, "
        "Path.mkdir(exist_ok=True) returns only when the path is a folder (else FileExistsError, caught before)",
    "fpc_ros.core.fileio.x_check_replaceable__mutmut_5": "why = '' for None: every later assignment is a non-empty "
        "text and only 'if why' reads it",
    "fpc_ros.core.fileio.x_current_umask__mutmut_11": "the umask set for an instant is 0o023 instead of 0o022: "
        "the old one, returned, is restored before anything else runs in the process",
    **{f"fpc_ros.core.frontends.xǁDescriptorFrontendǁ__call____mutmut_{k}": "Features' heatmap left to its "
       "default, None" for k in (16, 76)},
    "fpc_ros.core.frontends.xǁDescriptorFrontendǁ__call____mutmut_7": "'not kps and desc is None' for 'or': "
        "OpenCV's detectAndCompute returns None descriptors exactly when it finds no keypoint",
    f"fpc_ros.core.odometry.xǁStereoOdometryǁ_refine_guided__mutmut_23": "np.zeros((1, 2)) for no association: "
        "meas is read only when len(li) >= pose.min_inliers (>= 6)",
    f"fpc_ros.core.odometry.xǁStereoOdometryǁ_estimate__mutmut_16": "'>=' for '>' between fallback_radius_px and "
        "radius_px: they differ only when both radii are equal without a motion prior, where the prediction is the "
        "last pose: the added try repeats the first (same guess, radius and seeded P3P-RANSAC), same outcome",
    f"fpc_ros.core.odometry.xǁStereoOdometryǁ_associate_and_solve__mutmut_21": "astype(None) for astype(np.float64): "
        "numpy's dtype None is float64",
    **{f"fpc_ros.core.odometry.xǁStereoOdometryǁ_refine_guided__mutmut_{k}": "'<' for '<=' against "
       "pose.refine_inlier_px: only a reprojection residual (a float norm after P3P and LM) exactly at the "
       "threshold differs" for k in (46, 92)},
    f"{_PR}_discard_older__mutmut_2": "'<=' for '<': the paired stamp itself was popped (other side) or never "
                                      "pending (this side; duplicates return earlier), so no item has that stamp",
    # ros/fifo.py, ros/diagnostics.py
    "fpc_ros.ros.fifo.xǁFifoSlotǁ__init____mutmut_9": "_closed = None for False: it is only read as a truth value "
                                                     "(wait_for's predicate, then 'not'), where None is False",
    "fpc_ros.ros.diagnostics.xǁRightCxLogǁupdate__mutmut_10": "'<=' for '<' when restarting the hold: at a stamp "
                                                             "equal to the start it restarts at that same value",
    # ros/convert.py
    **{f"{_CV}x_{fn}__mutmut_{k}": "quat_from_R reads only the top-left 3x3 (its trace and entries [i, j], i, j < 3): "
       "a 4x3 or 3x4 slice gives the same quaternion" for fn, k in (("T_to_pose", 3), ("T_to_pose", 4),
                                                                    ("transform_msg", 12), ("transform_msg", 13))},
    **{f"{_CV}x_{fn}__mutmut_{k}": "reshape(-2, ...): numpy reads any negative size as 'the rest', like -1"
       for fn, k in (("calibration_to_camera_info", 21), ("calibration_to_camera_info", 26),
                     ("calibration_to_camera_info", 31), ("cloud_to_xyz", 11), ("cloud_to_xyz", 20),
                     ("keypoint_overlay", 17), ("keypoint_overlay", 23), ("matches_overlay", 20), ("xyz_to_cloud", 12))},
    **{f"{_CV}x_{fn}__mutmut_{k}": "dtype None where the values are float64 already: CameraCalibration's K, R, P and "
       "CameraInfo's d, p (array('d') / float64 ndarray)" for fn, k in (
        ("calibration_to_camera_info", 18), ("calibration_to_camera_info", 23), ("calibration_to_camera_info", 28),
        ("camera_info_to_calibration", 16), ("camera_info_to_calibration", 18), ("camera_info_to_calibration", 46),
        ("camera_info_to_calibration", 48))},
    **{f"{_CV}x_covariance_to_base__mutmut_{k}": "dtype None: the covariance enters a product with the float64 "
       "adjoint, which gives the same float64 values for any numeric input" for k in (9, 11)},
    **{f"{_CV}x_odometry_msg__mutmut_{k}": "dtype None: the message's covariance field stores any numeric array as "
       "float64 (an int64 array is converted)" for k in (15, 17, 33, 35)},
    f"{_CV}x_array_to_image__mutmut_47": "'>=' for '>': at equality the padding stacked is zero columns wide",
    f"{_CV}x_image_to_gray__mutmut_35": "'<=' for '<' before padding the last row: at equality the padding is empty",
    f"{_CV}x_image_to_gray__mutmut_43": "step*h + size zeros instead of step*h - size: the buffer is cut to step*h "
                                        "right after",
    **{f"{_CV}x_{fn}__mutmut_{k}": "clip's lower bound dropped on unsigned integers (never below 0)"
       for fn, k in (("image_to_gray", 66), ("compressed_to_gray", 21))},
    **{f"{_CV}x_compressed_to_gray__mutmut_{k}": "OpenCV's BGR2GRAY and BGRA2GRAY are one conversion taking 3 or 4 "
       "channels (same weights, alpha ignored): either code gives the same gray" for k in (38, 39, 41, 42)},
    **{f"{_CV}x_{fn}__mutmut_{k}": "the coordinates as floats: each is cast with int() before drawing"
       for fn, k in (("keypoint_overlay", 27), ("matches_overlay", 7))},
    **{f"{_CV}x_{fn}__mutmut_{k}": "cv2 drawing arguments that are its defaults or saturate to the same: thickness "
       "None (1), line type None or left out (LINE_8), colour 256 (255), thickness -2 (filled, as -1)"
       for fn, k in (("keypoint_overlay", 34), ("keypoint_overlay", 35), ("keypoint_overlay", 41),
                     ("matches_overlay", 27), ("matches_overlay", 41), ("matches_overlay", 57),
                     ("matches_overlay", 60))},
    f"{_CV}x_xyz_to_cloud__mutmut_27": "is_bigendian left out: PointCloud2's default is False, the value given",
    **{f"fpc_ros.ros.tf.x_transform_to_T__mutmut_{k}": "dtype None on the translation: three Python floats make a "
       "float64 array either way" for k in (27, 29)},
    **{f"fpc_ros.ros.tf.xǁCameraMountǁ_resolve__mutmut_{k}": "quat_from_R reads only the top-left 3x3: a 4x3 or 3x4 "
       "slice gives the same quaternion" for k in (23, 24)},
    **{f"fpc_ros.ros.tf.xǁCameraMountǁstatic_transforms__mutmut_{k}": "lookup(left, right) can only find a chain "
       "when right has a parent in the tree, which the next condition (right not in edges) excludes anyway: "
       "another lookup argument gives the same decision" for k in (12, 13)},
    "fpc_ros.ros.inputs.xǁStereoInputǁmatch_publishers__mutmut_36": "generation + 2 for + 1: a generation only has "
                                                                      "to differ from the earlier ones, and it does",
    "fpc_ros.tools.record.xǁRecorderǁ__init____mutmut_19": "'or' for 'and' before removing --overwrite's old bag: "
                                                           "check_replaceable refused links and files already, so "
                                                           "OUT is a real folder and both sides are true",
    # tools/results_doc.py
    **{f"fpc_ros.tools.results_doc.x_evo_check__mutmut_{k}": "an argument left out that equals its default (ate's "
       "align 'se3', rpe's delta 1)" for k in (16, 28, 35)},
    "fpc_ros.tools.results_doc.x_evo_check__mutmut_77": "correct_scale None for False: evo reads it as a truth value",
    "fpc_ros.tools.results_doc.x_build_parser__mutmut_46": "--config's default=None left out: argparse's default is "
                                                           "None",
    **{f"fpc_ros.tools.sweep.x_build_parser__mutmut_{k}": "default=None left out (--address, --workers): argparse's "
       "default is None" for k in (33, 40)},
    # train/losses.py
    "fpc_ros.train.losses.x_warp_map__mutmut_18": "padding_mode='zeros' left out: it is grid_sample's default",
    "fpc_ros.train.losses.x_warp_map__mutmut_14": "align_corners None for False: grid_sample then uses False (and "
                                                  "warns)",
    "fpc_ros.train.losses.x_consistent_targets__mutmut_154": "the kernel's arange left int64: squared and divided by "
                                                             "a float it gives the same float32 Gaussian",
    "fpc_ros.train.losses.x_self_repeatable_targets__mutmut_62": "the placeholder for a peak without correspondence "
                                                                 "-1000001 for -1e6 px: as far from every view-2 peak",
    "fpc_ros.train.losses.x_kl_consistency__mutmut_48": "log_softmax's dim left out on a 2-D (B, N) tensor: torch's "
                                                        "implicit dim is then 1, the one given (a warning only)",
    "fpc_ros.train.losses.x_kl_consistency__mutmut_51": "the second log_softmax's dim None for 1 on the 2-D (B, N) "
                                                        "tensor: torch's implicit dim is then 1 (a warning only)",
    "fpc_ros.train.losses.x__grid_for__mutmut_48": "q[..., 2:4] for q[..., 2:3]: the last axis has 3 entries, so "
                                                   "both slices are the third alone",
    "fpc_ros.train.losses.x__grid_for__mutmut_5": "meshgrid's indexing None for 'ij': torch's default is 'ij' (a "
                                                  "warning only)",
    "fpc_ros.train.losses.x_self_repeatable_targets__mutmut_49": "the y instead of the x of map12 tested for NaN: a pixel "
                                                                 "without correspondence is NaN in both (train.geometry)",
    # datasets/base.py
    "fpc_ros.datasets.base.x_read_gray__mutmut_25": "OpenCV's BGR2GRAY and BGRA2GRAY are one conversion taking 3 or 4 "
                                                   "channels (same weights): either code gives the same grey",
    **{f"fpc_ros.datasets.base.x_write_png__mutmut_{k}": "imencode's parameters left out: OpenCV's default PNG "
       "compression is 1 too (only its zlib strategy differs): another lossless PNG of the same pixels"
       for k in (11, 14)},
    "fpc_ros.datasets.base.xǁStereoSequenceǁground_truth_range__mutmut_14": "the empty range's stamps float64: "
                                                                             "Trajectory casts its stamps to int64",
    "fpc_ros.datasets.base.x_seconds_to_ns__mutmut_18": "quantize's rounding left out: the decimal context's default "
                                                       "is ROUND_HALF_EVEN, and the project never changes it",
    # tools/bench_node.py, tools/bench_startup.py
    "fpc_ros.tools.bench_node.x__run_node__mutmut_140": "the right camera_info's first stamp 1 for 0: both stamps "
                                                       "are set to the pair's before every publish",
    **{f"fpc_ros.tools.bench_node.x__parser__mutmut_{k}": "default=None left out (--frames, --domain-id): argparse's "
       "default is None" for k in (77, 91)},
    "fpc_ros.tools.bench_node.x__run_node__mutmut_219": "'break' for 'continue' on a None process in (proc, rec): "
                                                       "only rec can be None and it is the last",
    "fpc_ros.tools.bench_startup.x__camera__mutmut_25": "the texture's seed 1 for 0: another random texture, the same "
                                                        "in every run",
    "fpc_ros.tools.bench_startup.x__camera__mutmut_33": "one more row of random blocks: numpy fills row by row, so the "
                                                        "rows kept are the same values, and the extra one is cropped",
    "fpc_ros.tools.bench_startup.x__camera__mutmut_45": "the block kernel's dtype float64 for uint8: the image holds "
                                                        "the same integers 0..255, cast to uint8 by array_to_image",
    "fpc_ros.tools.bench_startup.x__camera__mutmut_27": "the random blocks left float: array_to_image casts them to "
                                                        "uint8 the way astype(np.uint8) does (truncation), same image",
    "fpc_ros.tools.bench_startup.x__camera__mutmut_37": "one more column of random blocks (cropped): another random "
                                                        "texture, the same in every run, as with another seed",
    "fpc_ros.tools.bench_startup.x_one_run__mutmut_109": "'<=' for '<' against the wait's deadline: only a clock "
                                                         "reading the deadline exactly differs, by one more 10 ms spin",
}

#: message-text mutants, not generated unless --strings
STRING_TYPES = ("string.wrap", "string.lower", "string.upper")

#: mutmut statuses that count as a caught mutant
CAUGHT = {"killed", "timeout", "segfault", "suspicious"}
#: ... and as an uncaught one ('no tests': no selected test even calls the mutated function)
MISSED = {"survived", "no tests"}


@dataclass
class ModuleResult:
    """Counts of one module's run; survivors and unchecked ones by mutant name."""

    key: str
    path: str
    statuses: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    workdir: str = ""
    #: for a sampled run: how many counted (non-equivalent) mutants the sample was drawn from
    population: int | None = None

    def counted(self) -> dict[str, str]:
        return {k: v for k, v in self.statuses.items() if k not in EQUIVALENT}

    @property
    def killed(self) -> int:
        return sum(v in CAUGHT for v in self.counted().values())

    @property
    def survivors(self) -> list[str]:
        return sorted(k for k, v in self.counted().items() if v in MISSED)

    @property
    def unchecked(self) -> int:
        return sum(v not in CAUGHT and v not in MISSED for v in self.counted().values())

    @property
    def checked(self) -> int:
        return self.killed + len(self.survivors)

    @property
    def interval(self) -> tuple[float, float] | None:
        """95 % Wilson interval of the killed fraction, in %, for a sampled run (None for a full one)."""
        if self.population is None or not self.checked:
            return None
        lo, hi = wilson_interval(self.killed, self.checked)
        return round(100.0 * lo, 1), round(100.0 * hi, 1)

    def as_dict(self) -> dict:
        d = {"module": self.key, "path": self.path, "killed": self.killed, "survived": len(self.survivors),
             "unchecked": self.unchecked, "equivalent": sum(k in EQUIVALENT for k in self.statuses),
             "killed_pct": round(100.0 * self.killed / self.checked, 1) if self.checked else None,
             "wall_s": round(self.wall_s, 1), "survivors": self.survivors, "workdir": self.workdir}
        if self.population is not None:
            d.update(sample=len(self.counted()), population=self.population,
                     ci95=list(self.interval) if self.interval else None)
        return d


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a binomial proportion k / n, as fractions."""
    if n <= 0 or not 0 <= k <= n:
        raise InputError(f"wilson_interval: need 0 <= k <= n and n > 0, got k={k}, n={n}")
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def draw_sample(names: list[str], n: int, seed: int) -> list[str]:
    """A seeded random sample of n of the counted (non-equivalent) mutant names, sorted; all of them when
    n >= their number. The same names and seed give the same sample whatever order the names come in."""
    pool = sorted(set(k for k in names if k not in EQUIVALENT))
    if n >= len(pool):
        return pool
    return sorted(random.Random(seed).sample(pool, n))


def parse_results(text: str) -> dict[str, str]:
    """``mutmut results --all true`` output -> {mutant name: status} (lines 'name: status')."""
    out = {}
    for line in text.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep and name.startswith("fpc_ros.") and "__mutmut_" in name:
            out[name] = status.strip()
    return out


def group_by_function(names: list[str]) -> dict[str, list[str]]:
    """Mutant names -> {function: [names]} ('fpc_ros.core.stereo.x_triangulate__mutmut_3' -> 'triangulate')."""
    out: dict[str, list[str]] = {}
    for n in names:
        fn = n.rsplit("__mutmut_", 1)[0].rsplit(".", 1)[-1]
        fn = fn[2:] if fn.startswith("x_") else fn.replace("xǁ", "").replace("ǁ", ".")
        out.setdefault(fn, []).append(n)
    for v in out.values():
        v.sort(key=lambda n: int(n.rsplit("__mutmut_", 1)[1]))
    return out


def _config(path: str, tests: tuple[str, ...], strings: bool, deselect: tuple[str, ...] = (),
            forkserver: bool = False) -> str:
    lines = ["[tool:pytest]", "testpaths = test", "markers =", "    slow: long runs", "", "[mutmut]",
             "source_paths = fpc_ros", "also_copy =\n    config\n    docs", f"only_mutate = {path}",
             *(["process_isolation = forkserver"] if forkserver else []),
             "pytest_add_cli_args_test_selection =" + "".join(f"\n    {t}" for t in tests),
             "pytest_add_cli_args =\n    -p\n    no:cacheprovider\n    -m\n    not slow"
             + "".join(f"\n    --deselect\n    {t}" for t in deselect)]
    if not strings:
        lines.append("disable_mutation_types =" + "".join(f"\n    {t}" for t in STRING_TYPES))
    return "\n".join(lines) + "\n"


def prepare(key: str, root: Path, strings: bool, resume: bool = False) -> Path:
    """A private copy of fpc_ros/ and test/ under root/key with a mutmut config for one module.

    With resume, an existing copy made with the same config is kept as it is: mutmut then runs only
    the mutants it has no result for (a run cut by its budget goes on where it stopped)."""
    path, tests = MODULES[key]
    work = root / key
    cfg = _config(path, tests, strings, DESELECT.get(key, ()), key in FORKSERVER)
    if resume and (work / "mutants").is_dir() and (work / "setup.cfg").is_file() \
            and (work / "setup.cfg").read_text() == cfg:
        return work
    if work.exists() or work.is_symlink():  # only a copy this tool made is replaced
        if work.is_symlink() or not (work / "setup.cfg").is_file() or not (work / "fpc_ros").is_dir():
            raise InputError(f"{work}: exists and is not a mutation work copy (no setup.cfg and fpc_ros/); "
                             "give another work folder or remove it yourself")
        shutil.rmtree(work)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "mutants")
    shutil.copytree(REPO / "fpc_ros", work / "fpc_ros", ignore=ignore)
    shutil.copytree(REPO / "test", work / "test", ignore=ignore)
    for extra in ("config", "docs"):  # the YAML / Fast DDS files and the manual tables tests read
        shutil.copytree(REPO / extra, work / extra, ignore=ignore)
    (work / "setup.cfg").write_text(cfg)
    return work


#: a mutant-name pattern no mutant matches: ``mutmut run`` with it generates the mutants and collects the
#: test statistics, then stops (nothing to run)
_LIST_ONLY = "fpc_ros.no_such_module_listing_only__mutmut_0"


def _mutmut(args: list[str], work: Path, env: dict, budget_s: float) -> None:
    with open(work / "mutmut_run.log", "a") as log:
        p = subprocess.Popen([sys.executable, "-m", "mutmut", *args], cwd=work, env=env,
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            p.wait(timeout=max(budget_s, 1.0))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, 15)
            p.wait(timeout=30)


def generated_mutants(work: Path, path: str) -> list[str]:
    """Names of the mutants mutmut generated for path in a work copy (its mutants/PATH.meta)."""
    meta = work / "mutants" / (path + ".meta")
    try:
        return sorted(json.loads(meta.read_text())["exit_code_by_key"])
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{meta}: no mutant list ({e}); see {work / 'mutmut_run.log'}") from None


def run_module(key: str, root: Path, jobs: int, budget_s: float, strings: bool, resume: bool = False,
               sample: int | None = None, seed: int = 0) -> ModuleResult:
    """Mutate one module in its copy, at most budget_s seconds; unfinished mutants stay 'not checked'.
    With sample, only a seeded random sample of that many counted mutants is run and reported."""
    work = prepare(key, root, strings, resume)
    env = dict(os.environ)
    env.setdefault("FPC_SHARED_DATA", str(REPO.parent / "shared" / "data"))
    t0 = time.monotonic()
    chosen: list[str] | None = None
    population = None
    if sample is None:
        _mutmut(["run", "--max-children", str(jobs)], work, env, budget_s)
    else:
        meta = work / "mutants" / (MODULES[key][0] + ".meta")
        if not meta.is_file():
            _mutmut(["run", "--max-children", str(jobs), _LIST_ONLY], work, env, budget_s)
        names = generated_mutants(work, MODULES[key][0])
        population = sum(n not in EQUIVALENT for n in names)
        chosen = draw_sample(names, sample, seed)
        done = json.loads(meta.read_text())["exit_code_by_key"]
        todo = [n for n in chosen if done.get(n) is None]
        left = budget_s - (time.monotonic() - t0)
        if todo and left > 0:
            _mutmut(["run", "--max-children", str(jobs), *todo], work, env, left)
    wall = time.monotonic() - t0
    r = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env,
                       capture_output=True, text=True, timeout=300)
    statuses = parse_results(r.stdout)
    if chosen is not None:
        statuses = {n: statuses.get(n, "not checked") for n in chosen}
    return ModuleResult(key, MODULES[key][0], statuses, wall, str(work), population)


def table(results: list[ModuleResult]) -> str:
    """Markdown table of the results; a sampled module's mutants read 'sample N of M' with its 95 % interval,
    and the 'all' row sums the full runs only (a sample's counts are not the module's)."""
    rows = ["| module | mutants | killed | survived | not run | killed % | 95 % interval | wall s |",
            "|---|---|---|---|---|---|---|---|"]
    tk = ts = 0
    for r in results:
        d = r.as_dict()
        if r.population is None:
            tk, ts = tk + r.killed, ts + len(r.survivors)
            n, ci = f"{len(r.counted())}", "-"
        else:
            n = f"sample {len(r.counted())} of {r.population}"
            ci = f"{r.interval[0]}-{r.interval[1]}" if r.interval else "-"
        rows.append(f"| {r.path} | {n} | {r.killed} | {len(r.survivors)} | {r.unchecked} | "
                    f"{d['killed_pct'] if d['killed_pct'] is not None else '-'} | {ci} | {r.wall_s:.0f} |")
    if tk + ts:
        rows.append(f"| all (full runs) | | {tk} | {ts} | | {100.0 * tk / (tk + ts):.1f} | | |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fpc_ros.eval.mutation", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  nice -n 10 python -m fpc_ros.eval.mutation --modules stereo,pose --jobs 2")
    ap.add_argument("--modules", default=",".join(MODULES), help=f"comma list of {', '.join(MODULES)} (default all)")
    ap.add_argument("--jobs", type=int, default=2, help="mutants tested at once (default 2)")
    ap.add_argument("--budget-s", type=float, default=1800.0, help="wall-time limit per module (default 1800)")
    ap.add_argument("--strings", action="store_true", help="also mutate the text of string literals")
    ap.add_argument("--workdir", help="where the copies go (default: a new temporary folder, kept)")
    ap.add_argument("--json", help="write the results as JSON here")
    ap.add_argument("--resume", action="store_true",
                    help="keep a module's existing work copy (same config) and run only its unfinished mutants; "
                         "wall s is then this run's only")
    ap.add_argument("--sample", type=int, help="run a seeded random sample of N of each module's mutants "
                                              "(equivalents excluded) instead of all; reported with a 95 %% interval")
    ap.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")
    a = ap.parse_args(argv)
    try:
        keys = [k.strip() for k in a.modules.split(",") if k.strip()]
        bad = [k for k in keys if k not in MODULES]
        if bad or not keys:
            raise InputError(f"--modules: {bad or a.modules!r} not among {', '.join(MODULES)}")
        if a.jobs < 1 or a.budget_s <= 0:
            raise InputError(f"--jobs must be >= 1 and --budget-s > 0, got {a.jobs} and {a.budget_s}")
        if a.sample is not None and a.sample < 1:
            raise InputError(f"--sample must be >= 1, got {a.sample}")
        if shutil.which("mutmut") is None and not (Path(sys.executable).parent / "mutmut").exists():
            raise InputError("mutmut is not installed: pip install -e .[dev]")
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    root = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="fpc_mutation_"))
    root.mkdir(parents=True, exist_ok=True)
    results = []
    for k in keys:
        print(f"[mutation] {k}: {MODULES[k][0]} against {' '.join(MODULES[k][1])} (work folder {root / k})",
              flush=True)
        try:
            r = run_module(k, root, a.jobs, a.budget_s, a.strings, a.resume, a.sample, a.seed)
        except InputError as e:
            print(f"error: {k}: {e}", file=sys.stderr)
            return 1
        results.append(r)
        d = r.as_dict()
        what = f"sample of {len(r.counted())} of {r.population} mutants, " if r.population is not None else ""
        ci = f", 95 % interval {r.interval[0]}-{r.interval[1]}" if r.interval else ""
        print(f"[mutation] {k}: {what}killed {r.killed}, survived {len(r.survivors)}, not run {r.unchecked}"
              f" ({d['killed_pct']} % killed{ci}) in {r.wall_s:.0f} s", flush=True)
        for fn, names in group_by_function(r.survivors).items():
            untested = sum(r.statuses[n] == "no tests" for n in names)
            print(f"  survived in {fn}: {len(names)}" + (f" ({untested} in code no selected test calls)"
                                                         if untested else "") + ": " + " ".join(
                n.rsplit("__mutmut_", 1)[1] for n in names))
    print(table(results))
    if a.json:
        write_text_atomic(Path(a.json), json.dumps([r.as_dict() for r in results], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
