"""An EDS file that is missing or is not an EDS is a configuration error naming the file,
wherever an object dictionary is built (the master, the simulated drives)."""

from __future__ import annotations

import can
import pytest

from drivers.cia402_master import Cia402Master
from drivers.eds import object_dictionary
from gaits.errors import ConfigError
from sim.drives import SimDriveSet
from tests.support import EDS


def test_the_drives_eds_gives_each_node_its_dictionary() -> None:
    od = object_dictionary(EDS, 7)
    assert 0x6064 in od  # position actual value, CiA 402
    assert od[0x1800][1].default == 0x180 + 7  # TPDO1's COB-ID, $NODEID + 0x180 in the EDS


def test_each_node_gets_a_dictionary_of_its_own_and_a_changed_file_is_read_again(
        tmp_path) -> None:
    a, b = object_dictionary(EDS, 7), object_dictionary(EDS, 7)
    assert a is not b and a[0x1800][1] is not b[0x1800][1]
    a[0x1800][1].default = 0x123  # one node's dictionary changed: the other's is not
    assert b[0x1800][1].default == 0x187 and object_dictionary(EDS, 7)[0x1800][1].default == 0x187
    assert object_dictionary(EDS, 9)[0x1800][1].default == 0x189  # the node id is in the key
    copy = tmp_path / "drive.eds"
    text = EDS.read_text(encoding="utf-8")
    copy.write_text(text, encoding="utf-8")
    assert object_dictionary(copy, 7)[0x1800][1].default == 0x187
    # the same size, and written within the file system's time resolution: read again
    copy.write_text(text.replace("$NODEID+0x180", "$NODEID+0x190"), encoding="utf-8")
    assert object_dictionary(copy, 7)[0x1800][1].default == 0x197


def test_a_missing_eds_is_named(tmp_path) -> None:
    missing = tmp_path / "nowhere.eds"
    with pytest.raises(ConfigError) as info:
        object_dictionary(missing, 1)
    assert info.value.key == "can.eds" and str(missing) in str(info.value)
    assert "cannot be read" in str(info.value)


def test_a_file_that_is_not_an_eds_is_named(tmp_path) -> None:
    bad = tmp_path / "bad.eds"
    bad.write_text("this is not [an EDS\n= at all\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        object_dictionary(bad, 1)
    assert str(bad) in str(info.value) and "not an EDS" in str(info.value)


def test_the_master_and_the_simulated_drives_refuse_a_missing_eds(robot, tmp_path) -> None:
    missing = tmp_path / "nowhere.eds"
    bus = can.Bus(interface="virtual", channel="eds-test", receive_own_messages=False)
    try:
        with pytest.raises(ConfigError, match=r"nowhere\.eds"):
            Cia402Master(bus, robot, missing)
        with pytest.raises(ConfigError, match=r"nowhere\.eds"):
            SimDriveSet(bus, robot, missing)
    finally:
        bus.shutdown()
