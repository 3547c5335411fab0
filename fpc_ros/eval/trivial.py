"""Trivial estimates made from the ground truth, for tests that must show their bounds can fail.

A bound on a trajectory says something only if a wrong trajectory misses it. These four are the
wrong trajectories a bound is checked against (each made from the ground truth itself, so they are
as good as a wrong estimate can be):

  stationary            every pose is the first ground-truth pose (the VO never moved)
  constant_velocity     the first ground-truth step repeated from the first pose (a motion model, no vision)
  one_frame_late        pose k is the ground truth of frame k - 1 (pose 0 stays): a one-frame stamp slip
  scaled(gt, 0.02)      every position 2 % further from the first one, rotations exact (a scale error)

Each takes and returns either a Trajectory (stamps kept) or an (N, 4, 4) array of T_world_cam.
TRIVIAL maps a name to its function with the default arguments; ``trivial_estimates(gt)`` gives all.
"""
from __future__ import annotations

import numpy as np

from fpc_ros.core.geometry import Trajectory, se3_inverse
from fpc_ros.errors import InputError

#: the scale error of the ``scaled`` estimate in TRIVIAL (fraction)
SCALE_ERROR = 0.02


def _poses(gt) -> np.ndarray:
    T = gt.T_world_cam if isinstance(gt, Trajectory) else np.asarray(gt, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) < 2:
        raise InputError(f"trivial estimate: ground truth must be at least 2 poses of shape (4, 4), "
                         f"got an array of shape {T.shape}")
    return T


def _like(gt, T: np.ndarray):
    return Trajectory(gt.stamps_ns, T) if isinstance(gt, Trajectory) else T


def stationary(gt):
    """Every pose is the first ground-truth pose."""
    T = _poses(gt)
    return _like(gt, np.repeat(T[:1], len(T), axis=0))


def constant_velocity(gt):
    """The first ground-truth step (T_0^-1 T_1) applied again at every frame, from the first pose."""
    T = _poses(gt)
    step = se3_inverse(T[0]) @ T[1]
    out = [T[0]]
    for _ in range(len(T) - 1):
        out.append(out[-1] @ step)
    return _like(gt, np.array(out))


def one_frame_late(gt):
    """Pose k is the ground truth of frame k - 1; pose 0 is the first ground-truth pose."""
    T = _poses(gt)
    return _like(gt, np.concatenate([T[:1], T[:-1]]))


def scaled(gt, error: float = SCALE_ERROR):
    """Positions moved (1 + error) times as far from the first position; rotations unchanged."""
    T = _poses(gt).copy()
    T[:, :3, 3] = T[0, :3, 3] + (1.0 + error) * (T[:, :3, 3] - T[0, :3, 3])
    return _like(gt, T)


TRIVIAL = {"stationary": stationary, "constant_velocity": constant_velocity,
           "one_frame_late": one_frame_late, "scaled": scaled}


def trivial_estimates(gt) -> dict:
    """{name: estimate} of every estimate in TRIVIAL, same type as ``gt``."""
    return {name: f(gt) for name, f in TRIVIAL.items()}
