"""Joint-target tables: the fitted joint angles of a gait over (parameter, phase), precomputed.

Fitting a curve to the chain costs about one to two milliseconds (:mod:`gaits.fit`;
``bench/gait.py``); a control loop at 100 Hz (the default; 200 Hz must work) wants its
joint targets in a small part of its period. A gait's joint angles depend only on its
parameter and its phase in the cycle, so they are fitted once on a grid — every
``param_step`` over the parameter range, ``phases`` samples per cycle — and read back by
Catmull–Rom interpolation: cubic and periodic in phase, cubic in the parameter. That is
C¹ in both, periodic with the gait period by construction, and a whole engine step on it
costs a few tens of microseconds. Tests bound its deviation from the direct fit.

Building a table is pure computation (a few seconds for a gait: about 3 s Turn-in-Place,
5 s Rectilinear, far longer on a slow or loaded CPU); the daemon builds its tables while
inactive, before motion is allowed, or loads them from a cache folder where they were built
once (:mod:`gaits.table_store`; ``[daemon] table_cache``, ``snakectl tables build``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gaits.fit import fit_cycle
from gaits.registry import GaitSpec
from gaits.robot import Robot
from gaits.timing import chain_params


class JointTargets(Protocol):
    """What the gait engine reads of a gait's table (:class:`JointTable` is one)."""

    def joint_targets_and_rates(self, param: float, phase: float
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass(frozen=True, eq=False)
class JointTable:
    """Fitted joint angles of one gait on a (parameter × phase) grid."""

    gait: str
    params: np.ndarray  # (P,) parameter grid, increasing
    q_rad: np.ndarray  # (P, F, n_joints) angles at phases k/F, k = 0..F−1
    fit_error_mm: np.ndarray  # (P, F) fit error at each grid point

    @property
    def phases(self) -> int:
        return int(self.q_rad.shape[1])

    def joint_targets(self, param: float, phase: float) -> np.ndarray:
        """Joint angles (rad) at a parameter within the grid and a phase in [0, 1)."""
        return self.joint_targets_and_rates(param, phase)[0]

    def joint_targets_and_rates(self, param: float, phase: float
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angles and their first and second derivatives with respect to the phase
        (rad, rad per cycle, rad per cycle²) — divide by T and T² for time rates."""
        p = self.params
        n_p = p.size
        u = (param - p[0]) / (p[1] - p[0])
        if not (-1e-9 <= u <= n_p - 1 + 1e-9):
            raise ValueError(f"parameter {param} outside the table [{p[0]}, {p[-1]}]")
        i = min(max(math.floor(u), 0), n_p - 2)
        x = u - i
        n_f = self.phases
        v = (phase % 1.0) * n_f
        k = math.floor(v)
        y = v - k
        # the neighbours' indices as Python ints (np.clip and np.arange on four numbers cost
        # more than the interpolation; the table is read every control cycle)
        rows = [min(max(r, 0), n_p - 1) for r in range(i - 1, i + 3)]
        cols = [c % n_f for c in range(k - 1, k + 3)]
        block = self.q_rad[rows][:, cols]  # (4, 4, n_joints)
        wp = _catmull_rom(x)
        if i == 0:  # no row below: reflect to keep the end cubic exact for linear data
            block = block.copy()
            block[0] = 2.0 * block[1] - block[2]
        if i + 2 > n_p - 1:
            block = block.copy()
            block[3] = 2.0 * block[2] - block[1]
        inner = np.einsum("i,ijk->jk", wp, block)  # (4, n_joints) along the phase
        q = _catmull_rom(y) @ inner
        dq = (_catmull_rom_d1(y) @ inner) * n_f
        ddq = (_catmull_rom_d2(y) @ inner) * n_f * n_f
        return q, dq, ddq


def _catmull_rom(x: float) -> np.ndarray:
    """Weights of the four neighbours (−1, 0, 1, 2) at fraction x ∈ [0, 1]."""
    x2 = x * x
    x3 = x2 * x
    return np.array([
        -0.5 * x3 + x2 - 0.5 * x,
        1.5 * x3 - 2.5 * x2 + 1.0,
        -1.5 * x3 + 2.0 * x2 + 0.5 * x,
        0.5 * x3 - 0.5 * x2,
    ])


def _catmull_rom_d1(x: float) -> np.ndarray:
    x2 = x * x
    return np.array([-1.5 * x2 + 2.0 * x - 0.5, 4.5 * x2 - 5.0 * x,
                     -4.5 * x2 + 4.0 * x + 0.5, 1.5 * x2 - x])


def _catmull_rom_d2(x: float) -> np.ndarray:
    return np.array([-3.0 * x + 2.0, 9.0 * x - 5.0, -9.0 * x + 4.0, 3.0 * x - 1.0])


def table_grid(spec: GaitSpec, param_step: float | None = None) -> np.ndarray:
    """The parameter grid of a table: ``spec``'s whole range in steps of about
    ``param_step`` (``limit`` / 12 by default)."""
    step = param_step if param_step is not None else spec.limit / 12.0
    n = round(2.0 * spec.limit / step)
    return np.linspace(-spec.limit, spec.limit, n + 1)


def build_table(spec: GaitSpec, robot: Robot, param_step: float | None = None,
                phases: int = 100) -> JointTable:
    """Fit ``spec`` on its whole parameter range (:func:`table_grid`)."""
    grid = table_grid(spec, param_step)
    q = np.empty((grid.size, phases, robot.joint_count))
    err = np.empty((grid.size, phases))
    for a, value in enumerate(grid):
        q[a], err[a] = fit_cycle(spec, chain_params(spec, float(value), robot), robot, phases)
    return JointTable(spec.name, grid, q, err)
