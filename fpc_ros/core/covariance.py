"""Pose covariance that grows with travelled distance, and the covariance of the motion between frames.

The core's per-frame covariance (pose.pose_covariance) is the uncertainty of one frame's pose against
the landmarks it tracks: with the default ``pose.covariance: landmarks`` each residual has the
covariance sigma_px^2 I + s s^T, s the pixel motion of a one-sigma slide of the landmark along its
triangulation ray (stereo depth sigma Z^2 sigma_d / (f b) at its birth keyframe), so it is the
frame's uncertainty against its anchor keyframe; it does not grow however far the camera went. The
odometry's real uncertainty accumulates: landmarks are born at keyframes from that keyframe's
(uncertain) pose, so every keyframe passes its whole uncertainty on. ``DriftCovariance`` keeps that
chain with right perturbations T_true = T_est exp(delta), delta = (x, y, z, rx, ry, rz) in the
camera frame:

    frame c tracked against anchor keyframe k:   S_c = Ad(T_kc^-1) S_k Ad(T_kc^-1)^T + s * C_c
    a keyframe at frame c becomes the anchor:    S_k <- S_c
    a frame without an estimate (lost, coasting on the motion model): S += Q_lost per frame

where C_c is the frame's own covariance and s = ``frame_scale`` = 0.7, fitted on the generated car
and drone sequences, seeds 3 and 4, FPC-Net and classical, with the windowed bundle adjustment on
(docs/vo.md, sixth session). C_c takes each landmark at its birth keyframe's stereo sigma (along
its ray) and knows nothing of the adjustment, which refines each new keyframe's pose and the
landmarks it sees with the stereo of two keyframes: the estimate is now better than C_c says, more
than the part C_c leaves out (the gross disparity tail, errors shared by consecutive keyframes)
makes it worse. With the adjustment off it is 2.0 (``CovarianceConfig.for_bundle(False)``, measured
the same way: 8 of 8 runs inside, worst-case margin +0.175; 0.7 there is overconfident); before the
sigma was taken along the ray, 2.5; with the older
``pose.covariance: residuals`` (sigma^2 from the residuals, landmarks exact) 10. The
rotation part of S_k, carried through Ad over the lever arm, makes the position uncertainty grow
with the distance travelled. The motion between consecutive frames b -> c (the twist) has
covariance s * C_c + Ad(T_bc^-1) s * C_b Ad(T_bc^-1)^T: their anchor's uncertainty cancels in the
difference (the landmark errors b and c share are counted in both: an upper bound).

Plain numpy; the node publishes S (pose) and the motion covariance / dt^2 (twist).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpc_ros.core.geometry import se3_inverse
from fpc_ros.errors import InputError


#: frame_scale fitted with bundle.enabled true / false (pose.covariance 'landmarks', sigma along the ray)
FRAME_SCALE_BUNDLE = 0.7
FRAME_SCALE_NO_BUNDLE = 2.0


@dataclass(frozen=True)
class CovarianceConfig:
    """Knobs of DriftCovariance (defaults measured on the generated car and drone sequences, docs/vo.md)."""

    #: multiplier on the per-frame covariance before it is accumulated (fitted with pose.covariance
    #: 'landmarks' and bundle.enabled on car and drone, renderer seeds 3 and 4, FPC-Net and classical;
    #: 2.0 with the bundle adjustment off (for_bundle), 10 for 'residuals')
    frame_scale: float = FRAME_SCALE_BUNDLE
    #: per frame without an estimate (lost, re-initialising): added position sigma, metres
    lost_sigma_m: float = 0.05
    #: per frame without an estimate: added rotation sigma, radians
    lost_sigma_rad: float = 0.01

    @classmethod
    def for_bundle(cls, bundle_enabled: bool) -> "CovarianceConfig":
        """The defaults for an odometry with the windowed bundle adjustment on (frame_scale 0.7) or off (2.0),
        each fitted on the generated car and drone sequences (docs/vo.md, "Sixth session: NEES")."""
        return cls(frame_scale=FRAME_SCALE_BUNDLE if bundle_enabled else FRAME_SCALE_NO_BUNDLE)

    def __post_init__(self):
        for name in ("frame_scale", "lost_sigma_m", "lost_sigma_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"covariance.{name}: must be a finite number > 0, got {v!r}")


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint (6, 6) of a rigid transform (4, 4) for (translation, rotation) perturbations."""
    R, t = T[:3, :3], T[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = tx @ R
    A[3:, 3:] = R
    return A


def transport(S: np.ndarray, T_ab: np.ndarray) -> np.ndarray:
    """Covariance (6, 6) of frame a's pose expressed as a perturbation of frame b = a * T_ab."""
    A = adjoint(se3_inverse(T_ab))
    out = A @ S @ A.T
    return 0.5 * (out + out.T)


class DriftCovariance:
    """Accumulated pose covariance along an odometry run; ``update`` once per frame, in order."""

    def __init__(self, cfg: CovarianceConfig | None = None):
        self.cfg = cfg or CovarianceConfig()
        self.reset()

    def reset(self) -> None:
        """Start over: the next pose defines the origin (zero uncertainty)."""
        self._T_anchor = None          # anchor keyframe pose (4, 4), world
        self._S_anchor = np.zeros((6, 6))
        self._prev = None              # (T_world_cam, scaled frame covariance) of the previous frame
        self.S = np.zeros((6, 6))      # last frame's accumulated covariance

    def update(self, T_world_cam: np.ndarray, frame_cov: np.ndarray, is_keyframe: bool,
               has_estimate: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """(accumulated pose covariance (6, 6), covariance (6, 6) of the motion since the previous
        frame or None) for one frame. ``frame_cov``: the core's covariance of this frame (NaN when
        it has none); ``has_estimate`` False for a lost frame."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        C = np.asarray(frame_cov, dtype=np.float64)
        ok = has_estimate and C.shape == (6, 6) and bool(np.all(np.isfinite(C)))
        s = self.cfg.frame_scale
        if self._T_anchor is None:
            # the first pose: the origin of the odometry frame, exact by definition
            self._T_anchor, self._S_anchor, self.S = T, np.zeros((6, 6)), np.zeros((6, 6))
            self._prev = (T, np.zeros((6, 6)))
            return self.S.copy(), None
        if not ok:
            # coasting or re-initialising: uncertainty grows, this pose anchors what follows
            q = np.r_[np.full(3, self.cfg.lost_sigma_m ** 2), np.full(3, self.cfg.lost_sigma_rad ** 2)]
            base = transport(self.S, se3_inverse(self._prev[0]) @ T)
            self.S = base + np.diag(q)
            self._T_anchor, self._S_anchor = T, self.S
            self._prev = (T, np.diag(q))
            return self.S.copy(), None
        Cs = s * 0.5 * (C + C.T)
        self.S = transport(self._S_anchor, se3_inverse(self._T_anchor) @ T) + Cs
        T_prev, C_prev = self._prev
        motion = Cs + transport(C_prev, se3_inverse(T_prev) @ T)
        if is_keyframe:
            self._T_anchor, self._S_anchor = T, self.S
        self._prev = (T, Cs)
        return self.S.copy(), motion


def position_nees(T_est: np.ndarray, S: np.ndarray, p_true: np.ndarray) -> float:
    """Normalised estimation error squared of the position: e^T (R S_tt R^T)^-1 e with e the
    world-frame position error, R the estimated rotation and S_tt the translation block of S."""
    R = T_est[:3, :3]
    P = R @ S[:3, :3] @ R.T
    e = T_est[:3, 3] - np.asarray(p_true, dtype=np.float64)
    try:
        return float(e @ np.linalg.solve(P, e))
    except np.linalg.LinAlgError:
        return float("inf")
