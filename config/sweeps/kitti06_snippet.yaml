# fpc_sweep grid: the KITTI 06 snippet of the shared data folder and a generated car sequence
# x two front ends x two keypoint budgets = 8 cells. Run from the repository root; inputs are
# relative to data_root, itself relative to this file (the shared data folder beside the repository).
# FPC_SWEEP_DATA on a worker replaces data_root there.
name: kitti06_snippet
config: ../fpc_vo.yaml
data_root: ../../../shared/data
inputs:
  - kitti: kitti
    sequence: "06"
  - generated: {kind: car, n_frames: 36, width: 620, height: 188, seed: 0}
frontends: [fpc_net, classical]
settings:
  keypoints.top_k: [500, 1000]
