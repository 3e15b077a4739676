"""Rectilinear gait: a travelling vertical wave along a reference arc (DESIGN.md point 6).

The paper gives only its parameters (f = −0.4 Hz, amplitude 60 mm, wavelength 390 mm,
turning by the reference curvature κ ∈ [−1.5e−3, 1.5e−3] 1/mm) and calls it a
caterpillar-like, anteriorly propagating body wave. Here, in material coordinates σ (3-D
arc length from the body centre):

- wave phase ``φ(σ, t) = σ/λ + f·t``; a crest keeps its phase, so it moves along the body at
  ``dσ/dt = −f·λ``: towards the head for f < 0 (the paper's sign), towards the tail for
  f > 0. An inextensible body with grounded troughs moves the way its lift wave travels
  (like a ruck pushed along a carpet), so f < 0 crawls forward.
- lift: each wavelength has a raised hump ``z = A·sin²(π ψ/d)`` over the fraction
  ``d = lift_fraction`` of it (``ψ = φ mod 1 < d``) and rests on the ground over the rest —
  the contact set. ``A`` is the hump height. The hump is C¹ where it meets the ground.
- plane: the ground projection follows a circular arc of curvature κ through the body
  frame origin, tangent to x there; a material point sits at the projected arc length
  ``p(σ) = ∫₀^σ √(1 − z_σ²) dσ'`` (so the body keeps its length in 3-D). ``p`` is read from
  a table of one wavelength, built once per parameter set.

The body frame is at the projection of the body centre (σ = 0), x along the arc's tangent.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from gaits.curve import Curve, cycle_phase
from gaits.errors import GaitParameterError, check_range

NAME = "rectilinear"
CURVATURE_LIMIT_PER_MM = 1.5e-3
#: what the chain variant changes in the gait's shape: nothing — amplitude, wavelength and
#: lift fraction stay the paper's. Its timing follows the robot's joint limits
#: (gaits/timing.py): with the first limits (4.8 rad/s, 20 rad/s², 200 rad/s³) it ran at
#: −0.25 Hz, because the paper's −0.4 Hz asks 4.9 rad/s and 55 rad/s² of the pitch joints.
CHAIN_VARIANT: dict[str, float] = {}
#: the paper's frequency (the sign sends the wave to the head): the fastest the gait runs
PAPER_FREQUENCY_HZ = -0.4
_TABLE_POINTS = 2049


@dataclass(frozen=True, slots=True)
class RectilinearParams:
    """Parameters of the Rectilinear gait. Checked on construction.

    Raises:
        GaitParameterError: a value is not finite or outside its range, or the hump would
            be steeper than vertical (A·π/(d·λ) ≥ 1).
    """

    curvature_per_mm: float
    frequency_hz: float = PAPER_FREQUENCY_HZ
    amplitude_mm: float = 60.0
    wavelength_mm: float = 390.0
    lift_fraction: float = 2.0 / 3.0  # hump over 2/3 of each wavelength, 1/3 on the ground
    body_length_mm: float = 800.0
    curvature_limit_per_mm: float = CURVATURE_LIMIT_PER_MM

    def __post_init__(self) -> None:
        lim = check_range("curvature_limit_per_mm", self.curvature_limit_per_mm, 0.0,
                          2.0 / self.body_length_mm, "1/mm")
        check_range("curvature_per_mm (κ)", self.curvature_per_mm, -lim, lim, "1/mm")
        f = check_range("frequency_hz", self.frequency_hz, -5.0, 5.0, "Hz")
        if abs(f) < 1e-3:
            raise GaitParameterError("|frequency_hz|", abs(f), 1e-3, 5.0, "Hz")
        check_range("amplitude_mm", self.amplitude_mm, 0.0, 200.0, "mm")
        check_range("wavelength_mm", self.wavelength_mm, 50.0, 4.0 * self.body_length_mm, "mm")
        check_range("lift_fraction", self.lift_fraction, 0.05, 1.0, "")
        check_range("body_length_mm", self.body_length_mm, 1.0, 1e5, "mm")
        steep = self.amplitude_mm * math.pi / (self.lift_fraction * self.wavelength_mm)
        check_range("hump slope A·π/(d·λ)", steep, 0.0, 0.95, "")

    @property
    def period_s(self) -> float:
        return 1.0 / abs(self.frequency_hz)

    @property
    def wave_speed_mm_s(self) -> float:
        """Speed of the lift wave along the body, + towards the head."""
        return -self.frequency_hz * self.wavelength_mm


def chain_variant(p: RectilinearParams) -> RectilinearParams:
    """The gait's shape as the 12-joint chain runs it (:data:`CHAIN_VARIANT`); the frequency
    is ``p``'s (the robot's comes from :func:`gaits.timing.chain_timing`)."""
    return dataclasses.replace(p, **CHAIN_VARIANT)


def with_period(p: RectilinearParams, period_s: float) -> RectilinearParams:
    """The same gait at another period, its wave's direction (the sign of f) kept."""
    return dataclasses.replace(p, frequency_hz=math.copysign(1.0 / period_s, p.frequency_hz))


def lift_mm(sigma_mm: np.ndarray, t_s: float, p: RectilinearParams) -> np.ndarray:
    """Height of material points σ at time t."""
    psi = np.mod(np.asarray(sigma_mm, dtype=float) / p.wavelength_mm + p.frequency_hz * t_s, 1.0)
    return np.where(psi < p.lift_fraction,
                    p.amplitude_mm * np.sin(math.pi * psi / p.lift_fraction) ** 2, 0.0)


def contact_mask(sigma_mm: np.ndarray, t_s: float, p: RectilinearParams) -> np.ndarray:
    """True where material point σ rests on the ground (outside the hump)."""
    psi = np.mod(np.asarray(sigma_mm, dtype=float) / p.wavelength_mm + p.frequency_hz * t_s, 1.0)
    return psi >= p.lift_fraction


@functools.cache
def _projection_table(p: RectilinearParams) -> tuple[np.ndarray, np.ndarray, float]:
    """Projected length over one wavelength: Q(ψ) for ψ ∈ [0, 1], and Q(1)."""
    psi = np.linspace(0.0, 1.0, _TABLE_POINTS)
    slope = np.where(psi < p.lift_fraction,
                     p.amplitude_mm * math.pi / (p.lift_fraction * p.wavelength_mm)
                     * np.sin(2.0 * math.pi * psi / p.lift_fraction), 0.0)
    dq = np.sqrt(1.0 - slope**2) * p.wavelength_mm  # d(projected length)/dψ
    # cumulative trapezoid; on 2049 points its error is far below a micrometre (tests check)
    q = np.concatenate([[0.0], np.cumsum(0.5 * (dq[1:] + dq[:-1]) * np.diff(psi))])
    return psi, q, float(q[-1])


def projected_length_mm(sigma_mm: np.ndarray, t_s: float, p: RectilinearParams) -> np.ndarray:
    """p(σ): ground-projected arc length from the body centre to material point σ."""
    psi_tab, q_tab, per_wave = _projection_table(p)

    def big_q(phi: np.ndarray) -> np.ndarray:
        whole = np.floor(phi)
        return whole * per_wave + np.interp(phi - whole, psi_tab, q_tab)

    phi = np.asarray(sigma_mm, dtype=float) / p.wavelength_mm + p.frequency_hz * t_s
    phi0 = p.frequency_hz * t_s
    return big_q(phi) - big_q(np.asarray(phi0))


def arc_xy(length_mm: np.ndarray, curvature_per_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Point at arc length ``length_mm`` on the circle of curvature κ tangent to x at 0."""
    th = curvature_per_mm * length_mm
    x = length_mm * np.sinc(th / math.pi)  # sin(θ)/κ, exact at κ = 0
    y = length_mm * 0.5 * th * np.sinc(th / (2.0 * math.pi)) ** 2  # (1 − cos θ)/κ
    return x, y


def body_curve(t_s: float, p: RectilinearParams, sigma_mm: np.ndarray) -> Curve:
    """The Rectilinear 3-D body curve at time ``t_s`` at material points ``sigma_mm``."""
    sigma = np.asarray(sigma_mm, dtype=float)
    xyz = np.empty((sigma.size, 3))
    xyz[:, 0], xyz[:, 1] = arc_xy(projected_length_mm(sigma, t_s, p), p.curvature_per_mm)
    xyz[:, 2] = lift_mm(sigma, t_s, p)
    return Curve(
        gait=NAME,
        t_s=float(t_s),
        phase=cycle_phase(t_s, p.period_s),
        sigma_mm=sigma,
        xyz_mm=xyz,
        contact=contact_mask(sigma, t_s, p),
        lift_mm=p.amplitude_mm,
    )
