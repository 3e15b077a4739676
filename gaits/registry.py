"""The explicit registry of gaits: name → how to build its parameters and its body curve.

A gait is named in :mod:`gaits.names` (:class:`~gaits.names.Gait`); here each name gets its
:class:`GaitSpec`, which also holds its labels for figures and tables (the paper's ``TiP``
and ``RL``, and its full title).

Each gait has one scalar control parameter (Turn-in-Place: the peak amplitude Ā in mm;
Rectilinear: the reference curvature κ in 1/mm; the turning gaits of :mod:`gaits.turning`:
their joint waves' amplitude a in rad), symmetric limits, and a period: the
paper's for the continuous curve (:meth:`GaitSpec.make_params`); the chain variant
(:meth:`GaitSpec.make_shape`) runs on the robot at the fastest period its joint limits
allow, never faster than the paper's (:func:`gaits.timing.chain_params`). Callers look
gaits up by name here; nothing dispatches on a name taken from a message by attribute
lookup.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaits import rectilinear, serpenoid, tip, turning
from gaits.curve import Curve
from gaits.errors import SnakectlError
from gaits.names import GAITS, Gait
from gaits.robot import Robot


class UnknownGaitError(SnakectlError, KeyError):
    """A gait name that is not in the registry."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


@dataclass(frozen=True)
class GaitSpec:
    """How to run one gait."""

    name: Gait
    display_name: str  # the paper's short label, for figures and tables only
    title: str  # the gait's full name, for figure titles
    parameter: str  # name of the control parameter, with its unit suffix
    unit: str
    limit: float  # |parameter| ≤ limit on the robot
    #: (parameter, robot) → the checked continuous curve's parameters at the paper's timing
    make_params: Callable[[float, Robot], Any]
    body_curve: Callable[[float, Any, np.ndarray], Curve]
    #: (parameter, robot) → the variant the 12-joint chain can realise (see gaits.fit) at
    #: the paper's timing; :func:`gaits.timing.chain_params` gives it at the robot's
    make_shape: Callable[[float, Robot], Any]
    #: (parameters, period in s) → the same gait at that period (the sign of a frequency,
    #: the wave's direction, kept)
    with_period: Callable[[Any, float], Any]
    #: the paper's period, s: the fastest the gait is ever run
    paper_period_s: float = 5.0
    #: None: a new parameter waits for the cycle boundary, like a gait switch (Turn-in-Place:
    #: its net turn is made over a whole cycle, and it is straight at the boundary). A
    #: duration in s: the shape depends smoothly on the parameter at every phase, so a new
    #: value blends in at the running phase over this long, the cycle running on.
    retune_blend_s: float | None = None

    def period_s(self, params: Any) -> float:
        return float(params.period_s)


def _tip_shape(amplitude_mm: float, robot: Robot) -> tip.TipParams:
    return tip.chain_variant(_tip_params(amplitude_mm, robot), robot.link_length_mm)


def _tip_params(amplitude_mm: float, robot: Robot) -> tip.TipParams:
    return tip.TipParams(amplitude_mm, body_length_mm=robot.body_length_mm)


def _rl_shape(curvature_per_mm: float, robot: Robot) -> rectilinear.RectilinearParams:
    return rectilinear.chain_variant(_rl_params(curvature_per_mm, robot))


def _rl_params(curvature_per_mm: float, robot: Robot) -> rectilinear.RectilinearParams:
    return rectilinear.RectilinearParams(curvature_per_mm, body_length_mm=robot.body_length_mm)


#: Rectilinear κ blend. A full −1.5e−3 → +1.5e−3 step swings yaw joints by up to 0.71 rad;
#: the smoothstep over b seconds adds at most 20.9, 7.5, 5.6 rad/s² and 452, 164, 120 rad/s³
#: for b = 0.5, 1, 1.25 s (measured on the tables at every phase at the first limits' 4 s
#: cycle, tests/gaits/test_table_engine.py checks it at the robot's timing). Chosen against the
#: first limits (200 rad/s³, 20 rad/s²); at the present ones (2000, 100) a shorter blend would
#: fit, but the blend is also what keeps the body's bend slower than the tracker's loop
#: (planner.closed_loop), so it stays.
RL_RETUNE_BLEND_S = 1.25


def _turning(template: serpenoid.Template, limit_rad: float
             ) -> Callable[[float, Robot], serpenoid.SerpenoidParams]:
    """(a, robot) → the gait's parameters: the joint waves are the chain variant itself."""
    def make(amplitude_rad: float, robot: Robot) -> serpenoid.SerpenoidParams:
        return turning.params(template, limit_rad, amplitude_rad, robot)

    return make


def _turning_spec(name: Gait, display: str, title: str, template: serpenoid.Template,
                  limit_rad: float) -> GaitSpec:
    make = _turning(template, limit_rad)
    return GaitSpec(name, display, title, "amplitude_rad", "rad", limit_rad, make,
                    serpenoid.body_curve, make_shape=make, with_period=serpenoid.with_period,
                    paper_period_s=turning.SOURCE_PERIOD_S)


SPECS: dict[Gait, GaitSpec] = {
    Gait.TIP: GaitSpec(
        Gait.TIP, "TiP", "Turn-in-Place", "amplitude_mm", "mm", tip.AMPLITUDE_LIMIT_MM,
        _tip_params, tip.body_curve, make_shape=_tip_shape, with_period=tip.with_period,
        paper_period_s=tip.PAPER_PERIOD_S),
    Gait.RECTILINEAR: GaitSpec(
        Gait.RECTILINEAR, "RL", "Rectilinear", "curvature_per_mm", "1/mm",
        rectilinear.CURVATURE_LIMIT_PER_MM, _rl_params, rectilinear.body_curve,
        make_shape=_rl_shape, with_period=rectilinear.with_period,
        paper_period_s=1.0 / abs(rectilinear.PAPER_FREQUENCY_HZ),
        retune_blend_s=RL_RETUNE_BLEND_S),
    Gait.OMEGA: _turning_spec(Gait.OMEGA, "Ω", "Omega Turn", turning.OMEGA,
                              turning.OMEGA_LIMIT_RAD),
    Gait.CMU_TURN: _turning_spec(Gait.CMU_TURN, "CMU", "CMU turn-in-place", turning.CMU_TURN,
                                 turning.CMU_TURN_LIMIT_RAD),
    Gait.CONICAL_SIDEWINDING: _turning_spec(
        Gait.CONICAL_SIDEWINDING, "Cone", "Conical sidewinding", turning.CONICAL_SIDEWINDING,
        turning.CONICAL_LIMIT_RAD),
    Gait.FREQUENCY_TURNING: _turning_spec(
        Gait.FREQUENCY_TURNING, "Freq", "Frequency turning", turning.FREQUENCY_TURNING,
        turning.FREQUENCY_TURNING_LIMIT_RAD),
}


def get_gait(name: str) -> GaitSpec:
    """Look a gait up by its name (a :class:`Gait` or its string).

    Raises:
        UnknownGaitError: naming the gait and the known ones.
    """
    try:
        return SPECS[Gait(name)]
    except KeyError:  # Gait.HOLD
        raise UnknownGaitError(f"{name!r} is a plan's wait, not a gait; known gaits: "
                               + ", ".join(GAITS)) from None
    except ValueError:
        known = ", ".join(GAITS)
        raise UnknownGaitError(f"unknown gait {name!r}; known gaits: {known}") from None


def display_name(gait: str) -> str:
    """The short label of a gait for figures and tables (``TiP``, ``RL``)."""
    return get_gait(gait).display_name
