"""Fitting a gait's body curve to the 12 joints of the alternating yaw/pitch chain.

Method (a backbone fit): the chain's 14 points (tail end, joints, head end) are matched to
the curve's material points at the same arc lengths, in the weighted least-squares sense,
over the 12 joint angles and the base pose of the middle link (midpoint, heading, pitch):

1. *Start*: link directions from the chords between consecutive material points; each joint
   angle is the rotation about its own axis that best turns the previous link onto its chord,
   from the middle link outwards (so errors do not pile up at one end).
2. *Refine*: Gauss–Newton steps with the analytic chain Jacobian
   (∂P_k/∂q_j = ±ω_j × (P_k − P_j)); two steps bring the residual to within a few µm of
   the optimum from that start, for both gaits over their whole parameter ranges.

Ground contact: the chain bends vertically only at its pitch joints, so between two pitch
joints (a *vertical segment*: links 0–1, 2–3, …, 10–11, and link 12) it is straight in
elevation. The z residuals of the segment ends (the pitch joints and the two tips) carry
the weight :data:`CONTACT_Z_WEIGHT`, so the chain takes the curve's heights there exactly
and is straight between them. A gait curve meant for the chain keeps one link length of
ground beyond its contact set (``ground_margin_mm``), which puts both ends of every segment
that holds a contact-set link on the ground: those links lie flat. ``link_contact`` is read
off the fitted chain — a link rests on the ground when both its ends are within
:data:`GROUND_TOLERANCE_MM` of it.

Joint angles are clipped to the joint limits; ``saturated`` says when that happened.
The fit error reported is the largest distance between a chain point and the curve's
material point of the same arc length (3-D; the planar part separately).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from gaits.chain import Base, ChainPose, _fk, joint_rotation, middle_link
from gaits.curve import Curve
from gaits.robot import Robot

#: weight of the z residual at the segment ends (pitch joints, tips); all others are 1
CONTACT_Z_WEIGHT = 10.0
#: a link whose two ends are this close to the ground rests on it
GROUND_TOLERANCE_MM = 2.0
GAUSS_NEWTON_STEPS = 2
_DAMPING = 1e-6


@dataclass(frozen=True, slots=True)
class FitResult:
    """Joint angles fitted to a curve, the placed chain and how well it follows the curve."""

    q_rad: np.ndarray  # (12,)
    base: Base
    pose: ChainPose
    link_contact: np.ndarray  # (13,) bool: the link rests on the ground
    fit_error_mm: float  # max 3-D distance chain point ↔ material point
    planar_error_mm: float  # the same in the ground plane
    saturated: bool  # a joint angle was clipped to its limit


@dataclass(frozen=True)
class _Layout:
    """What the fit needs to know about the chain, computed once per robot."""

    is_yaw: np.ndarray
    ell: float
    m: int
    n_pts: int
    side: np.ndarray  # (n_pts, n_joints): +1 / −1 where joint j moves point k, else 0
    limits: np.ndarray
    sqrt_w: np.ndarray  # (3·n_pts,) square roots of the residual weights


@functools.cache
def _layout(robot: Robot) -> _Layout:
    n_links = robot.link_count
    n_pts = n_links + 1
    m = middle_link(robot)
    is_yaw = robot.is_yaw
    side = np.zeros((n_pts, robot.joint_count))
    for j in range(1, robot.joint_count + 1):
        if j >= m + 1:
            side[j + 1:, j - 1] = 1.0
        else:
            side[:j, j - 1] = -1.0
    w = np.ones((n_pts, 3))
    nodes = [0, *(j.index for j in robot.joints if j.axis == "pitch"), n_links]
    w[nodes, 2] = CONTACT_Z_WEIGHT
    return _Layout(is_yaw, robot.link_length_mm, m, n_pts, side,
                   robot.position_limits_rad, np.sqrt(w).ravel())


def fit_sigma_mm(robot: Robot) -> np.ndarray:
    """Material points a curve must be sampled at for :func:`fit_curve`: every chain point
    and every link midpoint, tail to head (27 for 13 links; even indices are chain points)."""
    return -0.5 * robot.body_length_mm + 0.5 * robot.link_length_mm * np.arange(
        2 * robot.link_count + 1)


def fit_curve(curve: Curve, robot: Robot, start: FitResult | None = None) -> FitResult:
    """Fit the chain to ``curve``, sampled at :func:`fit_sigma_mm` (27 material points).

    With ``start`` (the fit of a nearby instant) one Gauss–Newton step from it replaces the
    chord start and the two steps.
    """
    lay = _layout(robot)
    if curve.xyz_mm.shape != (2 * robot.link_count + 1, 3):
        raise ValueError(f"curve sampled at {curve.xyz_mm.shape[0]} points; sample it at "
                         "fit_sigma_mm(robot)")
    material = curve.xyz_mm[::2]  # the chain points' material positions
    x = _start(material, lay) if start is None else _warm(start, lay)
    sw = lay.sqrt_w
    for _ in range(GAUSS_NEWTON_STEPS if start is None else 1):
        pose = _pose(x, lay)
        r = (pose.points_mm - material).ravel() * sw
        jac = _jacobian(x, pose, lay) * sw[:, None]
        jtj = jac.T @ jac + _DAMPING * np.eye(jac.shape[1])  # Levenberg: guards a flat link
        x = x - np.linalg.solve(jtj, jac.T @ r)

    q = x[5:]
    q_clipped = np.clip(q, -lay.limits, lay.limits)
    saturated = bool(np.any(q_clipped != q))
    x[5:] = q_clipped
    pose = _pose(x, lay)
    err = pose.points_mm - material
    z = pose.points_mm[:, 2]
    return FitResult(
        q_rad=q_clipped,
        base=Base((float(x[0]), float(x[1]), float(x[2])), float(x[3]), float(x[4])),
        pose=pose,
        link_contact=np.maximum(np.abs(z[:-1]), np.abs(z[1:])) <= GROUND_TOLERANCE_MM,
        fit_error_mm=float(np.sqrt((err**2).sum(axis=1)).max()),
        planar_error_mm=float(np.hypot(err[:, 0], err[:, 1]).max()),
        saturated=saturated,
    )


def _pose(x: np.ndarray, lay: _Layout) -> ChainPose:
    return _fk(x[5:], lay.is_yaw, lay.ell, lay.m, x[:3], x[3], x[4])


def _warm(start: FitResult, lay: _Layout) -> np.ndarray:
    b = start.base
    return np.concatenate([b.xyz_mm, [b.yaw_rad, b.pitch_rad], start.q_rad])


def _start(target: np.ndarray, lay: _Layout) -> np.ndarray:
    """Chord start: each joint turns the previous link onto its chord, middle outwards."""
    d = np.diff(target, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    m = lay.m
    n_j = lay.is_yaw.size
    q = np.zeros(n_j)
    yaw = math.atan2(d[m, 1], d[m, 0])
    pitch = math.atan2(-d[m, 2], math.hypot(d[m, 0], d[m, 1]))
    x0 = np.concatenate([0.5 * (target[m] + target[m + 1]), [yaw, pitch], q])
    pose = _pose(x0, lay)  # only rots[m] is used from here; the rest is rebuilt in the loops
    rots = pose.rotations.copy()
    for i in range(m + 1, n_j + 1):
        v = rots[i - 1].T @ d[i]
        q[i - 1] = math.atan2(v[1], v[0]) if lay.is_yaw[i - 1] else math.atan2(-v[2], v[0])
        rots[i] = rots[i - 1] @ joint_rotation(bool(lay.is_yaw[i - 1]), q[i - 1])
    for i in range(m - 1, -1, -1):
        v = rots[i + 1].T @ d[i]
        q[i] = math.atan2(-v[1], v[0]) if lay.is_yaw[i] else math.atan2(v[2], v[0])
        rots[i] = rots[i + 1] @ joint_rotation(bool(lay.is_yaw[i]), q[i]).T
    x0[5:] = q
    return x0


def _jacobian(x: np.ndarray, pose: ChainPose, lay: _Layout) -> np.ndarray:
    """∂(points)/∂(centre, yaw, pitch, q): shape (3·n_pts, 5 + n_joints)."""
    pts = pose.points_mm
    rots = pose.rotations
    m = lay.m
    n_j = lay.is_yaw.size
    # world axis of joint j (1-based): a column of the link frame on the base side of it
    frame = np.where(np.arange(1, n_j + 1) >= m + 1, np.arange(0, n_j), np.arange(1, n_j + 1))
    col = np.where(lay.is_yaw, 2, 1)
    omega = rots[frame, :, col]  # (n_j, 3)
    rel = pts[:, None, :] - pts[None, 1:n_j + 1, :]  # P_k − P_j, (n_pts, n_j, 3)
    dq = np.cross(omega[None, :, :], rel) * lay.side[:, :, None]  # (n_pts, n_j, 3)
    centre = x[:3]
    dyaw = np.cross(np.array([0.0, 0.0, 1.0]), pts - centre)
    dpitch = np.cross(rots[m][:, 1], pts - centre)
    jac = np.empty((lay.n_pts, 3, 5 + n_j))
    jac[:, :, :3] = np.eye(3)[None, :, :]
    jac[:, :, 3] = dyaw
    jac[:, :, 4] = dpitch
    jac[:, :, 5:] = dq.transpose(0, 2, 1)
    return jac.reshape(3 * lay.n_pts, 5 + n_j)
