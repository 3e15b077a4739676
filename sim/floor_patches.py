"""A floor whose friction varies: seeded square patches, each with its own axial and lateral
coefficients (``[patches]`` in ``config/world_mujoco.toml``).

Each patch of ``size_mm`` × ``size_mm`` multiplies the world's axial and lateral Coulomb
coefficients by two factors drawn uniformly and independently in ``1 ± spread`` (±30 % in
the ``varied`` profile: a real floor's spread from worn to clean, dusty to not). The
pattern is ``period_m`` wide and repeats beyond it (the arenas are a few metres; 20 m by
default), drawn once from ``seed`` with NumPy's PCG64: the same seed, the same floor.

How the world applies it (:class:`sim.mujoco_world.MujocoWorld`), and why so. The
anisotropy lives in the explicit capsule–floor ``<pair>``s: a pair carries five
coefficients in the contact's own frame, which MuJoCo's capsule–plane collider lays along
the capsule, so ``friction[0]`` is the link's axial and ``friction[1]`` its lateral
coefficient. Contacts made from geoms instead mix the two geoms' *three* coefficients
(the larger, or the one of higher ``priority``) into one sliding coefficient for both
tangent directions: isotropic. So a tiled floor of geoms with ``priority`` would lose the
anisotropy, and tiles with pairs would need 26 pairs per tile (tens of thousands for a
room). MuJoCo reads ``model.pair_friction`` afresh at every collision, so the world sets
each capsule's pair to the patch under the capsule's midpoint before each substep: 26
look-ups, no new geoms, no callback, the contact frame untouched. A capsule (one link,
61.5 mm) takes one patch's coefficients: patches are meant to be larger than a link
(100 mm in the ``varied`` profile), and a link across a border takes the patch its middle
is on; the midpoint is the previous substep's (≤ 6 ms, under a millimetre, late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaits.errors import check_range


@dataclass(frozen=True, slots=True)
class FrictionPatches:
    """The patches' settings: side (mm), spread (fraction), seed, repeat period (m)."""

    size_mm: float = 100.0
    spread: float = 0.3
    seed: int = 0
    period_m: float = 20.0

    def __post_init__(self) -> None:
        check_range("patch_size_mm", self.size_mm, 1.0, 10_000.0, "mm")
        check_range("patch_spread", self.spread, 0.0, 0.9, "")
        check_range("patch_period_m", self.period_m, 1e-3 * self.size_mm, 1000.0,
                    "m (at least one patch)")


class PatchField:
    """The factors of every patch, drawn once (see the module doc)."""

    def __init__(self, patches: FrictionPatches) -> None:
        self.patches = patches
        self.n = max(1, math.ceil(patches.period_m * 1e3 / patches.size_mm))
        rng = np.random.default_rng(patches.seed)
        s = patches.spread
        #: (2, n, n): axial and lateral factor of patch (i, j), x index i, y index j
        self.factors = rng.uniform(1.0 - s, 1.0 + s, size=(2, self.n, self.n))
        self._inv = 1e3 / patches.size_mm  # patches per m

    def at(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The axial and lateral factors at the points ``xy_m`` (k, 2), metres."""
        idx = np.floor(np.asarray(xy_m, dtype=float) * self._inv).astype(np.int64) % self.n
        return self.factors[0, idx[:, 0], idx[:, 1]], self.factors[1, idx[:, 0], idx[:, 1]]
