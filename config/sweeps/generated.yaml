# fpc_sweep grid: two generated car sequences x two front ends x two keypoint budgets = 8 cells.
# Paths are relative to this file (config) or to data_root (inputs); docs/evaluation.md has the format.
name: generated
config: ../fpc_vo.yaml            # base settings (fpc_vo params file); the overrides below replace its values
inputs:
  - generated: {kind: car, n_frames: 30, width: 620, height: 188, seed: 0}
  - generated: {kind: car, n_frames: 30, width: 620, height: 188, seed: 1}
frontends: [fpc_net, classical]
settings:                         # dotted names of config/fpc_vo.yaml, each with its list of values
  keypoints.top_k: [300, 1000]
