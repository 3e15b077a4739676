"""Contact weighting of the articulated chain, revisited against the rigid-body world.

The articulated model (:class:`sim.sources.ChainSource`) weights each friction sample by a
height band: 1 on the ground (≤ 2 mm), falling linearly to 0 at 5 mm. A rigid body on a
plane puts no load on a link that ramps up off the ground, and presses its lifted links'
weight onto the few patches that are down. Two options, by name (``RunConfig.contact``):

- ``band`` — the band above (the default; the maps the planner uses are swept with it);
- ``ground`` — only samples really on the ground carry friction (≤ 2 mm: the joint fit's
  tolerance), each with weight 1, no ramp;
- ``load`` — the ground samples carry friction in proportion to their normal load: the
  whole body's weight spread over them as an elastic foundation of uniform stiffness would
  (the loads linear in position, ``N = a + b·x + c·y``, balancing the weight and its moments
  about the centre of mass; the least-norm solution of the balance), with samples that
  would pull dropped and the rest solved again. A weight of 1 is the load per length of
  the body lying flat.

Coulomb friction scales with the normal load, the shape-centric model's viscous friction
with the weight; ``load`` gives the viscous model the rigid body's distribution of the load.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gaits.robot import Robot
from sim.body import Body
from sim.errors import SimulationError
from sim.sources import CONTACT_FULL_MM, ChainSource, contact_weight, ground_chain, link_samples

WEIGHTINGS: tuple[str, ...] = ("band", "ground", "load")


def ground_weights(height_mm: np.ndarray) -> np.ndarray:
    """1 where a sample lies on the ground (≤ the fit's tolerance), else 0."""
    return (np.asarray(height_mm) <= CONTACT_FULL_MM).astype(float)


def load_weights(r_mm: np.ndarray, height_mm: np.ndarray, length_mm: np.ndarray
                 ) -> np.ndarray:
    """Normal load per length of each sample over that of the flat body (see the module).

    Raises:
        SimulationError: no sample on the ground.
    """
    on = np.asarray(height_mm) <= CONTACT_FULL_MM
    if not on.any():
        raise SimulationError("no link on the ground to carry the body")
    w = np.asarray(length_mm, dtype=float)
    com = (w[:, None] * r_mm).sum(axis=0) / w.sum()
    total = w.sum()  # the weight, in units of the load per length lying flat
    idx = np.flatnonzero(on)
    for _ in range(idx.size):
        a = np.vstack([np.ones(idx.size), r_mm[idx, 0] - com[0], r_mm[idx, 1] - com[1]])
        lam = np.linalg.lstsq(a @ a.T, np.array([total, 0.0, 0.0]), rcond=None)[0]
        n = a.T @ lam  # loads on the ground samples (force units: length × flat load)
        if (n >= -1e-9 * total).all():
            out = np.zeros(w.size)
            out[idx] = np.maximum(n, 0.0) / w[idx]
            return out
        idx = idx[n > 0.0]  # drop the samples that would pull the body down
    raise SimulationError("no load distribution with every ground sample pressing")


class WeightedChainSource(ChainSource):
    """:class:`ChainSource` with the contact weighting ``weighting`` (see the module)."""

    def __init__(self, joints_at: Callable[[float], np.ndarray], robot: Robot,
                 samples_per_link: int = 6, dt_s: float = 1e-3,
                 weighting: str = "band") -> None:
        if weighting not in WEIGHTINGS:
            raise SimulationError(f"contact weighting {weighting!r}; known: "
                                  f"{', '.join(WEIGHTINGS)}")
        super().__init__(joints_at, robot, samples_per_link, dt_s)
        self.weighting = weighting

    def _weights(self, pts: np.ndarray, h: np.ndarray) -> np.ndarray:
        if self.weighting == "ground":
            return ground_weights(h)
        if self.weighting == "load":
            return load_weights(pts, h, self.length)
        return contact_weight(h)

    def _frame(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts, h, tangent = link_samples(ground_chain(self.joints_at(t_s), self.robot), self.frac)
        return pts, tangent, self._weights(pts, h)

    def __call__(self, t_s: float) -> Body:
        pts, tangent, weight = self._frame(t_s)
        before, _, _ = self._frame(t_s - self.dt)
        after, _, _ = self._frame(t_s + self.dt)
        return Body(self.length, pts, tangent, (after - before) / (2.0 * self.dt), weight)

    def cycle(self, period_s: float, steps: int) -> list[Body]:
        """One period on the grid, material velocities from the neighbouring instants (as
        :meth:`ChainSource.cycle`)."""
        h = period_s / steps
        frames = [self._frame(k * h) for k in range(steps)]
        return [Body(self.length, xy, tangent,
                     (frames[(k + 1) % steps][0] - frames[k - 1][0]) / (2.0 * h), weight)
                for k, (xy, tangent, weight) in enumerate(frames)]
