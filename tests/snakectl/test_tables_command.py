"""``snakectl tables build``: the daemon's joint tables built ahead of time into its cache
folder, with progress on stderr and a JSON summary; a second run loads what the first wrote.

The fit itself is replaced by a table of the right grid and shape (tests/gaits/
test_table_store.py covers the files with real tables): a full table takes tens of seconds
here, and this is about the command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gaits import table_store
from gaits.names import GAITS, MAPPED_GAITS
from gaits.table import JointTable, table_grid
from snakectl.cli import main


@pytest.fixture
def builds(monkeypatch) -> list[str]:
    calls: list[str] = []

    def build(spec, robot, param_step, phases):
        calls.append(spec.name)
        grid = table_grid(spec, param_step)
        q = np.linspace(-0.1, 0.1, grid.size * phases * robot.joint_count)
        return JointTable(spec.name, grid, q.reshape(grid.size, phases, robot.joint_count),
                          np.zeros((grid.size, phases)))

    monkeypatch.setattr(table_store, "build_table", build)
    return calls


def test_build_then_load_with_progress_and_a_summary(tmp_path, capsys, builds):
    cache = tmp_path / "tables"
    assert main(["tables", "build", "--cache", str(cache), "--json"]) == 0
    out, err = capsys.readouterr()
    first = json.loads(out)
    assert first["cache"] == str(cache)
    assert [r["gait"] for r in first["tables"]] == list(MAPPED_GAITS) == builds
    assert {r["status"] for r in first["tables"]} == {"built"}
    for row in first["tables"]:
        assert (cache / row["file"].rsplit("/", 1)[1]).is_file()
        assert f"{row['gait']}: built" in err
    assert main(["tables", "build", "--cache", str(cache), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert {r["status"] for r in again["tables"]} == {"loaded"} and len(builds) == 2
    assert [r["file"] for r in again["tables"]] == [r["file"] for r in first["tables"]]


def test_the_folder_from_the_daemon_configuration_and_the_gaits_asked(tmp_path, capsys,
                                                                      builds):
    cfg = tmp_path / "daemon.toml"
    cfg.write_text('[daemon]\ntable_cache = "kept"\n')
    assert main(["tables", "build", "--config", str(cfg), "--gait", "omega"]) == 0
    assert builds == ["omega"] and len(list((tmp_path / "kept").glob("omega-*.npz"))) == 1
    assert capsys.readouterr().out == ""  # no --json: progress only, on stderr
    assert main(["tables", "build", "--cache", str(tmp_path / "all"), "--gait", "all"]) == 0
    assert builds[1:] == list(GAITS)


def test_a_configuration_without_a_cache_or_an_unwritable_folder_is_refused(tmp_path, capsys,
                                                                             builds):
    cfg = tmp_path / "daemon.toml"
    cfg.write_text('[daemon]\ntable_cache = ""\n')
    assert main(["tables", "build", "--config", str(cfg)]) == 2
    assert "table_cache" in capsys.readouterr().err
    blocked = tmp_path / "file"
    blocked.write_text("")
    assert main(["tables", "build", "--cache", str(blocked / "tables")]) == 2
    assert "cannot be made" in capsys.readouterr().err and builds == []
