"""Viscous anisotropic friction (paper eq. local_friction_force) and its exact solver.

At a contact point with local velocity ``(v_t, v_n)`` (tangential towards the head, normal
to the left) the force per unit contact length is

    f_t = −(μ_b H(−v_t) + μ_f H(v_t)) v_t,    f_n = −μ_n v_n.

The force is minus the gradient of the dissipation potential
``ψ(v) = ½ μ_±(v_t) v_t² + ½ μ_n v_n²``, which is convex and C¹ (the two half-parabolas meet
with zero slope at v_t = 0). Both the quasi-static condition (zero net wrench) and one
implicit step of the second-order dynamics are therefore the stationarity condition of a
strictly convex, piecewise quadratic function of ξ,

    Φ(ξ) = ½ ξᵀ M ξ − cᵀ ξ + Σ_contact w ψ(a·ξ + u_t, b·ξ + u_n),

with ``M = 0`` (quasi-static) or ``M = ρ I / h`` (implicit step). On each sign pattern of the
tangential velocities Φ is an exact quadratic. :func:`solve` is Newton over the pieces
(a semismooth Newton method with an Armijo line search on Φ): it solves the linear system of
the current piece and stops when the solution lies on the piece it was computed for — then
it is the exact minimiser, up to rounding, not an approximation within a tolerance.

Units: coefficients in N·s/m² (force per metre of contact per m/s of slip), converted here to
kg/(mm·s) for the mm-based internals: 1 N·s/m² = 1e-3 kg/(mm·s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.errors import check_range
from sim.body import Prepared
from sim.errors import SolverError

#: N·s/m² → kg/(mm·s)
SI_TO_MM = 1e-3
MAX_NEWTON = 60


@dataclass(frozen=True, slots=True)
class Friction:
    """Viscous friction coefficients per unit contact length, N·s/m².

    Defaults (see :mod:`sim.params` for the reasoning): anterior (forward) slip is the
    easiest, posterior (backward) slip 1.5× harder, lateral slip 2× — the anisotropy
    ``μ_f < μ_b < μ_n`` of a snake's belly and of the paper's robot, which is built to
    resist backward and sideways sliding.
    """

    mu_f: float = 200.0
    mu_b: float = 300.0
    mu_n: float = 400.0

    def __post_init__(self) -> None:
        for name in ("mu_f", "mu_b", "mu_n"):
            check_range(name, getattr(self, name), 0.0, 1e7, "N·s/m²")

    @property
    def is_zero(self) -> bool:
        return self.mu_f == 0.0 and self.mu_b == 0.0 and self.mu_n == 0.0


def wrench(xi: np.ndarray, prep: Prepared, fr: Friction) -> np.ndarray:
    """Net friction wrench on the body frame at body velocity ξ (kg·mm/s², kg·mm²/s²)."""
    vt = prep.a @ xi + prep.u_t
    vn = prep.b @ xi + prep.u_n
    mt = np.where(vt > 0.0, fr.mu_f, fr.mu_b) * SI_TO_MM
    ft = -mt * vt * prep.weight
    fn = -fr.mu_n * SI_TO_MM * vn * prep.weight
    return prep.a.T @ ft + prep.b.T @ fn


def _phi(xi: np.ndarray, m: np.ndarray, c: np.ndarray, prep: Prepared, kf: float, kb: float,
         kn: float) -> float:
    vt = prep.a @ xi + prep.u_t
    vn = prep.b @ xi + prep.u_n
    mt = np.where(vt > 0.0, kf, kb)
    return float(0.5 * xi @ m @ xi - c @ xi
                 + 0.5 * (prep.weight * (mt * vt * vt + kn * vn * vn)).sum())


def solve(m: np.ndarray, c: np.ndarray, prep: Prepared, fr: Friction,
          xi0: np.ndarray) -> tuple[np.ndarray, int]:
    """ξ with ``M ξ − F(ξ) = c`` (F the friction wrench), exactly; also the Newton count.

    ``M`` is (3, 3) symmetric positive semidefinite; M + the friction Hessian must be
    positive definite (some contact, or mass).

    Raises:
        SolverError: the system is singular (no mass and too little contact to hold the
            body), or Newton did not land on a consistent piece (not seen in practice).
    """
    kf, kb, kn = fr.mu_f * SI_TO_MM, fr.mu_b * SI_TO_MM, fr.mu_n * SI_TO_MM
    w = prep.weight
    a, b = prep.a, prep.b
    h_n = m + b.T @ ((kn * w)[:, None] * b)
    g_n = b.T @ (kn * w * prep.u_n) - c
    xi = np.asarray(xi0, dtype=float).copy()
    scale = 1.0 + float(np.abs(prep.u_t).max(initial=0.0))
    for it in range(1, MAX_NEWTON + 1):
        vt = a @ xi + prep.u_t
        fwd = vt > 0.0
        kt = np.where(fwd, kf, kb) * w
        hess = h_n + a.T @ (kt[:, None] * a)
        grad_lin = g_n + a.T @ (kt * prep.u_t)  # ∇Φ = hess·ξ + grad_lin on this piece
        try:
            xi_p = np.linalg.solve(hess, -grad_lin)
        except np.linalg.LinAlgError:
            raise SolverError("singular system: no mass and too little ground contact "
                              f"({w.size} contact samples) to hold the body") from None
        if not np.all(np.isfinite(xi_p)):
            raise SolverError("singular system: the solution is not finite")
        vt_p = a @ xi_p + prep.u_t
        tol = 1e-9 * (scale + float(np.abs(vt_p).max(initial=0.0)))
        # on the piece: forward points still move forward, the others not, up to rounding
        if np.all(np.where(fwd, vt_p >= -tol, vt_p <= tol)):
            return xi_p, it
        # off the piece: damped step towards the piece's minimiser (Φ is convex)
        d = xi_p - xi
        phi0 = _phi(xi, m, c, prep, kf, kb, kn)
        slope = float((hess @ xi + grad_lin) @ d)  # < 0: d is a descent direction
        step = 1.0
        while step > 1e-12:
            trial = xi + step * d
            if _phi(trial, m, c, prep, kf, kb, kn) <= phi0 + 1e-4 * step * slope:
                break
            step *= 0.5
        xi = xi + step * d
    raise SolverError(f"piecewise Newton did not settle on a sign pattern in {MAX_NEWTON} steps")
