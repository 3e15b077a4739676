"""Configuration edge: where files are found and read, once, into frozen objects.

Order of precedence for the robot description: the ``--robot FILE`` option, then the
``SNAKECTL_ROBOT`` environment variable, then ``config/robot.toml`` of this checkout.
"""

from __future__ import annotations

import os
from pathlib import Path

from gaits.errors import ConfigError
from gaits.robot import Robot, robot_from_toml
from sim.world import World

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROBOT_FILE = REPO_ROOT / "config" / "robot.toml"
#: each world the simulated robot moves in (sim.world.ROBOT_WORLDS) → the control-to-action
#: maps regressed from it (``make maps-mujoco``, ``make maps``): what the planner and the
#: tracker use for a robot in that world
WORLD_MAP_FILES = {World.MUJOCO: REPO_ROOT / "maps" / "mujoco.json",
                   World.ARTICULATED: REPO_ROOT / "maps" / "articulated.json"}
#: the rigid-body world's description file (``--world-file`` overrides it)
WORLD_FILE = REPO_ROOT / "config" / "world_mujoco.toml"


def world_map_file(world: World, profile: str = "default") -> Path:
    """The maps the planner uses in ``world`` under the world file's ``profile``: those
    regressed in that profile, ``maps/mujoco_<profile>.json`` (``make maps-mujoco-varied``),
    where the profile is not ``default`` and they exist; else the world's own."""
    if world is World.MUJOCO and profile != "default":
        own = REPO_ROOT / "maps" / f"mujoco_{profile}.json"
        if own.is_file():
            return own
    return WORLD_MAP_FILES[world]
ROBOT_ENV = "SNAKECTL_ROBOT"


def robot_path(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The robot description file to use, by the documented order of precedence."""
    if explicit:
        return Path(explicit)
    env = os.environ.get(ROBOT_ENV)
    if env:
        return Path(env)
    return DEFAULT_ROBOT_FILE


def load_robot(explicit: str | os.PathLike[str] | None = None) -> Robot:
    """Read and check the robot description.

    Raises:
        ConfigError: the file is missing, unreadable, or breaks a rule.
    """
    path = robot_path(explicit)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("robot file", str(path), f"cannot be read ({exc.strerror})") from None
    return robot_from_toml(text, source=str(path))
