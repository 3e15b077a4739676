"""Shared fixtures, built on the helpers of :mod:`tests.support`: the robot description of
this checkout, its gait tables and maps (loaded once per session); for the bus tests, a free
loopback endpoint per test, a 'daemon' peer listening on it and a second peer connected to
it (peer mode, multicast scouting off)."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from drivers.loopback import free_endpoint
from snakectl.config import REPO_ROOT, load_robot
from tests import support

if TYPE_CHECKING:  # not imported at run time, as in tests.support
    from gaits.maps import GaitMaps
    from gaits.robot import Robot
    from gaits.table import JointTable


def pytest_itemcollected(item: pytest.Item) -> None:
    """The tests marked ``processes`` run one after another on one worker (pytest-xdist,
    ``--dist loadgroup``): each starts several programs that keep deadlines on the wall
    clock, and two such sets at once on two cores would miss them. ``make test`` runs them
    from the files that say ``mark.processes`` (the Makefile's ``PROCESS_TEST_FILES``): a
    test marked another way would be left out, so it stops the run here."""
    if item.get_closest_marker("processes"):
        item.add_marker(pytest.mark.xdist_group("processes"))
        if "mark.processes" not in _source(item.path):
            raise pytest.UsageError(f"{item.nodeid} is marked processes, but its file does not "
                                    "say mark.processes: make test would not run it")


@functools.cache
def _source(path: Path) -> str:
    return path.read_text(encoding="utf-8")


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()


@pytest.fixture(scope="session")
def tables(robot: Robot) -> dict[str, JointTable]:
    """The joint table of each gait for :func:`robot`, from the simulation's cache folder
    (``config/daemon_sim.toml``'s ``table_cache``, ``out/tables``): built by the first test
    process that needs them, loaded bit for bit by every other (each build is some 18 s of
    CPU; the file's key holds every input, tests/gaits/test_table_store.py)."""
    # imported here: the VM's socketcan tests need no scipy
    from gaits.table_store import tables_for

    return tables_for(robot, cache=REPO_ROOT / "out" / "tables")


@pytest.fixture(scope="session")
def maps() -> GaitMaps:
    """The maps the simulated robot plans and tracks with (maps/articulated.json)."""
    return support.articulated_maps()


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@pytest.fixture
def daemon(endpoint: str) -> Iterator:
    """The listening peer, as the daemon would open it."""
    from drivers.zenoh_config import ZenohConfig, open_session

    session = open_session(ZenohConfig(robot=support.ROBOT, listen=(endpoint,)))
    yield session
    session.close()


@pytest.fixture
def peer(daemon, endpoint: str) -> Iterator:
    """A second peer, connected to the daemon's endpoint, listening nowhere."""
    from drivers.zenoh_config import ZenohConfig, open_session

    session = open_session(ZenohConfig(robot=support.ROBOT, connect=(endpoint,), listen=()))
    yield session
    session.close()
