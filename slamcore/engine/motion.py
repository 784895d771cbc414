"""Odometry motion model (Probabilistic Robotics, ch. 5.4) with GMapping's noise gains.

The odometry increment between two odometry poses is decomposed into a first rotation
``rot1``, a translation ``trans`` and a second rotation ``rot2`` (Thrun, Burgard, Fox 2005,
Table 5.5). Driving backwards is decomposed with a negative ``trans`` so that ``rot1`` stays
small. The noise standard deviations grow linearly with the motion, as GMapping's
``MotionModel::drawFromMotion`` does (not with the variance, as in the book's alphas):

- ``sigma_trans = srr * |trans| + srt * (|rot1| + |rot2|)``   [m]
- ``sigma_rot_i = stt * |rot_i| + str * |trans|``               [rad]

each floored by ``min_sigma_translation`` / ``min_sigma_rotation`` so that zero motion keeps a
proper (narrow) density.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.geometry import between, compose, wrap_angles

__all__ = ["OdometryIncrement", "OdometryMotionModel", "decompose"]


@dataclass(frozen=True, slots=True)
class OdometryIncrement:
    """Odometry motion ``(rot1 rad, trans m, rot2 rad)`` in the frame of the previous pose."""

    rot1: float
    trans: float
    rot2: float

    @property
    def rotation(self) -> float:
        """Total heading change, rad."""
        return float(wrap_angles(self.rot1 + self.rot2))

    def as_pose(self) -> np.ndarray:
        """The increment as a relative pose ``(dx, dy, dtheta)`` (3,)."""
        return np.array(
            [
                self.trans * np.cos(self.rot1),
                self.trans * np.sin(self.rot1),
                self.rotation,
            ]
        )


def decompose(odom_before: np.ndarray, odom_after: np.ndarray) -> OdometryIncrement:
    """Split the motion between two odometry poses (3,) into ``rot1, trans, rot2``.

    Notes
    -----
    Probabilistic Robotics, Table 5.5, lines 2-4; a motion pointing backwards (more than 90
    degrees from the heading) gets a negative translation. Below 1 mm of travel ``rot1`` is 0
    and ``trans`` the (signed) motion along the heading.
    """
    delta = between(np.asarray(odom_before, float), np.asarray(odom_after, float))
    trans = float(np.hypot(delta[0], delta[1]))
    if trans < 1e-3:
        return OdometryIncrement(0.0, float(delta[0]), float(delta[2]))
    rot1 = float(np.arctan2(delta[1], delta[0]))
    if abs(rot1) > 0.5 * np.pi:
        rot1 = float(wrap_angles(rot1 + np.pi))
        trans = -trans
    rot2 = float(wrap_angles(delta[2] - rot1))
    return OdometryIncrement(rot1, trans, rot2)


class OdometryMotionModel:
    """Sample and evaluate ``p(x_t | x_{t-1}, u)`` for an odometry increment ``u``.

    Parameters
    ----------
    srr : translation sigma per metre of translation, m/m.
    srt : translation sigma per radian of rotation, m/rad.
    str_ : rotation sigma per metre of translation, rad/m.
    stt : rotation sigma per radian of rotation, rad/rad.
    min_sigma_translation, min_sigma_rotation : floors, m and rad.
    """

    def __init__(
        self,
        srr: float = 0.1,
        srt: float = 0.1,
        str_: float = 0.2,
        stt: float = 0.2,
        min_sigma_translation: float = 0.002,
        min_sigma_rotation: float = 0.001,
    ) -> None:
        self.srr, self.srt, self.str_, self.stt = srr, srt, str_, stt
        self.min_sigma_translation = min_sigma_translation
        self.min_sigma_rotation = min_sigma_rotation

    @classmethod
    def from_config(cls, config) -> OdometryMotionModel:
        """Build from a :class:`slamcore.engine.config.MotionConfig`."""
        return cls(
            config.srr,
            config.srt,
            config.str_,
            config.stt,
            config.min_sigma_translation,
            config.min_sigma_rotation,
        )

    def sigmas(self, u: OdometryIncrement) -> np.ndarray:
        """Standard deviations of ``(rot1 rad, trans m, rot2 rad)``, shape (3,)."""
        trans = abs(u.trans)
        rot1, rot2 = abs(u.rot1), abs(u.rot2)
        return np.array(
            [
                max(self.stt * rot1 + self.str_ * trans, self.min_sigma_rotation),
                max(self.srr * trans + self.srt * (rot1 + rot2), self.min_sigma_translation),
                max(self.stt * rot2 + self.str_ * trans, self.min_sigma_rotation),
            ]
        )

    def predict(self, poses: np.ndarray, u: OdometryIncrement) -> np.ndarray:
        """Noise-free prediction ``x (+) u`` for poses (N, 3)."""
        return compose(poses, u.as_pose()[None, :])

    def sample(
        self, poses: np.ndarray, u: OdometryIncrement, rng: np.random.Generator
    ) -> np.ndarray:
        """Draw ``x_t ~ p(x_t | x_{t-1}, u)`` for each of the poses (N, 3).

        Notes
        -----
        Probabilistic Robotics, Table 5.6 (sample_motion_model_odometry), with the linear
        sigma gains of GMapping.
        """
        poses = np.asarray(poses, dtype=np.float64)
        n = poses.shape[0]
        noise = rng.standard_normal((n, 3)) * self.sigmas(u)[None, :]
        rot1 = u.rot1 + noise[:, 0]
        trans = u.trans + noise[:, 1]
        rot2 = u.rot2 + noise[:, 2]
        step = np.column_stack((trans * np.cos(rot1), trans * np.sin(rot1), rot1 + rot2))
        return compose(poses, step)

    def local_covariance(self, u: OdometryIncrement) -> np.ndarray:
        """Covariance (3, 3) of the motion error in the frame of the predicted pose.

        The book's ``(rot1, trans, rot2)`` noise is propagated through the first-order
        Jacobian of ``x (+) u`` and expressed in the predicted pose's frame; it is the
        Gaussian used as the motion prior inside the improved proposal.
        """
        s = self.sigmas(u)
        c1, s1 = np.cos(u.rot1), np.sin(u.rot1)
        # d(dx, dy, dtheta) / d(rot1, trans, rot2) in the previous pose's frame
        jac = np.array([[-u.trans * s1, c1, 0.0], [u.trans * c1, s1, 0.0], [1.0, 0.0, 1.0]])
        heading = u.rotation
        ch, sh = np.cos(heading), np.sin(heading)
        to_local = np.array([[ch, sh, 0.0], [-sh, ch, 0.0], [0.0, 0.0, 1.0]])
        full = to_local @ jac
        cov = full @ np.diag(s**2) @ full.T
        floor = np.array(
            [self.min_sigma_translation, self.min_sigma_translation, self.min_sigma_rotation]
        )
        return cov + np.diag(floor**2)

    def log_density(
        self, candidates: np.ndarray, poses: np.ndarray, u: OdometryIncrement
    ) -> np.ndarray:
        """``log p(candidates | poses, u)``: candidates (N, K, 3), previous poses (N, 3) -> (N, K).

        A normalized Gaussian in the predicted pose's frame (see :meth:`local_covariance`).
        """
        predicted = self.predict(poses, u)
        error = between(predicted[:, None, :], candidates)
        cov = self.local_covariance(u)
        information = np.linalg.inv(cov)
        mahalanobis = np.einsum("nki,ij,nkj->nk", error, information, error)
        _, logdet = np.linalg.slogdet(2.0 * np.pi * cov)
        return -0.5 * (mahalanobis + logdet)
