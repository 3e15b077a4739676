"""The gaits' names: the one place a gait is named.

:class:`Gait` is the spelling the bus, the plans, the map files, the command line and the
logs use; :data:`GAITS` holds every gait in a fixed order. What each gait is — its
parameter, limits, curve and timing — is its :class:`~gaits.registry.GaitSpec`, looked up
by name in :mod:`gaits.registry` (which also holds the paper's short labels, ``TiP`` and
``RL``, for figures). Kept apart from the registry so that what only needs the names (the
wire types, the command line's parser) imports no numerical code.
"""

from __future__ import annotations

from enum import StrEnum


class Gait(StrEnum):
    """The gaits by name (a :class:`str`: ``Gait.TIP == "tip"``)."""

    TIP = "tip"
    RECTILINEAR = "rectilinear"
    #: the turning gaits Turn-in-Place is compared with (gaits.turning, docs/turning.md)
    OMEGA = "omega"
    CMU_TURN = "cmu-turn"
    CONICAL_SIDEWINDING = "conical-sidewinding"
    FREQUENCY_TURNING = "frequency-turning"
    #: not a gait: a plan's wait (``snakectl.plan/1``, the fleet's schedule). A waypoint of
    #: ``hold`` keeps the robot still at the previous waypoint's pose until its time; nothing
    #: runs it but the tracker and the daemon's plan (not a direct gait, not a robot's gait)
    HOLD = "hold"


#: every gait, in a fixed order (a plan's waypoint table stores the index: new gaits go
#: last); not :attr:`Gait.HOLD`, which no engine runs
GAITS: tuple[Gait, ...] = tuple(g for g in Gait if g is not Gait.HOLD)
#: the gaits every map set has a control-to-action map for (gaits.maps.GaitMaps holds one
#: for each, and may hold the other turning gaits' too: GaitMaps.gaits): the paper's pair, the
#: robot's gaits unless its description says (gaits.robot.DEFAULT_GAITS), whose joint tables
#: the daemon builds (gaits.table.tables_for); a plan naming a gait the maps do not hold is
#: refused where the maps are needed
MAPPED_GAITS: tuple[Gait, ...] = (Gait.TIP, Gait.RECTILINEAR)
#: the gaits that turn the body in place, compared side by side (sim.turn_comparison)
TURNING_GAITS: tuple[Gait, ...] = (Gait.TIP, Gait.OMEGA, Gait.CMU_TURN,
                                   Gait.CONICAL_SIDEWINDING, Gait.FREQUENCY_TURNING)
