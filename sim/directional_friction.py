"""Friction that depends on which way a link slides along itself: more backward than forward
(``backward_friction_ratio`` in ``[friction]`` of ``config/world_mujoco.toml``).

The paper's robot "is designed to produce anisotropic friction between its body and
ground", and the shape-centric model it is compared with has it as a *backward* viscous
coefficient above the forward one (:mod:`sim.friction`: ``μ_b > μ_f``): a skin of scales,
or wheels and ratchets, that slides head-first more easily than tail-first. MuJoCo's
friction cones are symmetric (a contact's coefficient holds in both senses of each tangent
direction, condim 3, 4 or 6 alike; a ``<pair>``'s five coefficients are per direction, not
per sense), so the world makes the difference itself, as a coefficient:

- before each substep, each capsule's axial coefficient is the forward one (the world's
  ``μ_axial``, times its patch's factor) times ``1 + (r − 1)·s(f, N)``, where
  ``f`` is the axial friction force the floor put on the capsule in the last substep
  (positive forwards, towards the head: the floor *holding the link back from sliding
  backward*), ``N`` its normal force, ``r`` the ratio, ``s`` the smoothstep from 0 (at and
  below 5 % of the forward friction ``μ_axial·N``: none at rest) to 1 (at and above
  ``ε = 1/2`` of it);
- a capsule that had no normal force in the last substep (in the air, about to land) takes
  its coefficient by its slip instead: the backward one moving backward (above 1 mm/s,
  along a smoothstep from rest), the forward one else — a contact's first substep has no
  force yet to go by, and a link that lands sliding backward (a gait's lifted links do,
  and MuJoCo's contacts hop a sliding body: their convex relaxation lifts a contact
  sliding at ``v`` by ``μ·v``) must not get it at the forward coefficient;
- the solver then finds the contact force as it does any other, inside the elliptic cone of
  that coefficient, sticking where it can. A link sliding backward has ``r·μ_axial·N``
  along it, one sliding forward ``μ_axial·N``, across either ``μ_lateral`` as before; a
  link at rest with no load along it has the forward coefficient (no extra friction at
  all); one held against a backward load holds up to ``r·μ_axial·N`` (as ``ε ≤ 1`` makes
  sure: the coefficient is ``r`` times before the load reaches the forward friction), one
  against a forward load up to ``μ_axial·N`` — the skin's two static frictions.

Why the force's sense and not the slip's: the coefficient changes only where the axial
force passes through zero, which a contact's force does continuously (through sticking),
so the bound moves where it does not act and nothing chatters; a rule on the slip speed
steps the bound while the contact slides on it, one substep late, and on these 0.18 kg
links (6 ms substeps) it flips the slip's sign every substep unless smoothed over some
50 mm/s — above the slip speeds the gaits have. Why a coefficient and not an extra force
(``xfrc_applied``, ``(r − 1)·μ·N`` against the slip): a friction coefficient can only take
energy out — the solver bounds the force by the cone and never drives a contact past rest —
where an explicit force of that size reverses a link's slip within a substep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.errors import check_range

#: the fractions of the forward friction between which the coefficient rises to the backward
#: one (below the first, not at all: a body at rest keeps exactly the forward coefficient)
RAMP_FROM, RAMP_TO = 0.05, 0.5
#: a capsule coming down on the floor takes the backward coefficient from this backward slip
LANDING_SLIP_M_S = 1e-3


@dataclass(frozen=True, slots=True)
class DirectionalFriction:
    """Backward over forward axial friction (``ratio``; 1 would be symmetric)."""

    ratio: float = 1.0

    def __post_init__(self) -> None:
        check_range("backward_friction_ratio", self.ratio, 1.0, 20.0, "")

    def axial_factor(self, axial_force_n: np.ndarray, forward_limit_n: np.ndarray,
                     axial_velocity_m_s: np.ndarray) -> np.ndarray:
        """What each contact's forward axial coefficient is multiplied by, for the axial
        friction force the floor put on it (N, positive forwards), its forward friction
        limit ``μ_axial·N`` then (N) and its velocity along its link now (m/s, positive
        forwards). On the ground: 1 for a force backward or none (sliding or pushed
        forward, at rest) or below 5 % of the forward limit, ``ratio`` from half of it
        up, a smoothstep between.
        Off the ground (no normal force: landing next): by the slip, 1 moving forward or
        still, ``ratio`` moving backward faster than ``LANDING_SLIP_M_S``."""
        f = np.asarray(axial_force_n, dtype=float)
        lim = np.asarray(forward_limit_n, dtype=float)
        on = lim > 0.0
        held = np.divide(f, lim, out=np.zeros_like(f), where=on)  # of the forward friction
        by_force = (held - RAMP_FROM) / (RAMP_TO - RAMP_FROM)
        by_slip = np.asarray(axial_velocity_m_s, dtype=float) * (-1.0 / LANDING_SLIP_M_S)
        s = np.clip(np.where(on, by_force, by_slip), 0.0, 1.0)
        return np.asarray(1.0 + (self.ratio - 1.0) * (s * s * (3.0 - 2.0 * s)), dtype=float)
