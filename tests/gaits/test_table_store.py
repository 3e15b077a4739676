"""The joint tables kept on disk (gaits.table_store): a stored table loads bit for bit,
any change of an input is a new key, a bad file is rebuilt with a warning and never used,
and a file appears under its final name whole or not at all.

One small table (3 parameters × 4 phases) is built for the module; a rebuild is counted
through the module's build function, which is given that same table back (a table is a
pure function of its inputs, and these tests are about the file, not the fit)."""

from __future__ import annotations

import dataclasses
import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from gaits import table_store, timing
from gaits.registry import get_gait
from gaits.table import JointTable, build_table
from gaits.table_store import (
    TableBeingBuilt,
    _build_lock,
    cached_table,
    load_table,
    save_table,
    table_key,
    table_path,
    tables_for,
)
from gaits.timing import chain_timing, timing_to_json

GAIT = "rectilinear"
PHASES = 4


@pytest.fixture(scope="module")
def spec():
    return get_gait(GAIT)


@pytest.fixture(scope="module")
def step(spec) -> float:
    return spec.limit  # grid −limit, 0, +limit


@pytest.fixture(scope="module")
def small(spec, step, robot) -> JointTable:
    return build_table(spec, robot, step, PHASES)


@pytest.fixture
def builds(monkeypatch, small) -> list[tuple]:
    """Every call of the store's build function, answered with the module's table."""
    calls: list[tuple] = []

    def build(spec, robot, param_step, phases):
        calls.append((spec.name, param_step, phases))
        return small

    monkeypatch.setattr(table_store, "build_table", build)
    return calls


def _same(a: JointTable, b: JointTable) -> None:
    assert a.gait == b.gait
    for name in ("params", "q_rad", "fit_error_mm"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs in its bits"


def test_a_stored_table_loads_bit_for_bit(tmp_path, spec, step, robot, small, builds):
    first, how = cached_table(spec, robot, tmp_path, step, PHASES)
    assert how == "built" and len(builds) == 1
    _same(first, small)
    name = table_path(tmp_path, GAIT, table_key(spec, robot, step, PHASES)).name
    assert sorted(p.name for p in tmp_path.iterdir()) == [  # the file, and its build lock
        f".{name.removesuffix('.npz')}.lock", name]
    again, how = cached_table(spec, robot, tmp_path, step, PHASES)
    assert how == "loaded" and len(builds) == 1, "a matching file must not be rebuilt"
    _same(again, small)
    assert again.joint_targets(0.3 * spec.limit, 0.4).tobytes() == \
        small.joint_targets(0.3 * spec.limit, 0.4).tobytes()


def test_every_input_is_in_the_key(spec, step, robot):
    key = table_key(spec, robot, step, PHASES)
    assert len(key) == 64 and key == table_key(spec, robot, step, PHASES)
    longer = dataclasses.replace(robot, body_length_mm=robot.body_length_mm + 1.0)
    j0 = robot.joints[0]
    limits = dataclasses.replace(j0.limits, position_rad=j0.limits.position_rad * 0.9)
    one_joint = dataclasses.replace(
        robot, joints=(dataclasses.replace(j0, limits=limits), *robot.joints[1:]))
    others = {
        "link length": table_key(spec, longer, step, PHASES),
        "a joint's limit": table_key(spec, one_joint, step, PHASES),
        "phases": table_key(spec, robot, step, PHASES + 1),
        "param_step": table_key(spec, robot, step / 2, PHASES),
        "the gait": table_key(get_gait("tip"), robot, step, PHASES),
        "the gait's limit": table_key(dataclasses.replace(spec, limit=spec.limit * 0.5),
                                      robot, step, PHASES),
    }
    for what, other in others.items():
        assert other != key, f"changing {what} must change the key"


def test_the_key_follows_the_fitting_code(monkeypatch, spec, step, robot):
    key = table_key(spec, robot, step, PHASES)
    monkeypatch.setattr(table_store, "code_digest", lambda: "0" * 64)
    assert table_key(spec, robot, step, PHASES) != key
    monkeypatch.undo()
    assert table_key(spec, robot, step, PHASES) == key
    monkeypatch.setattr(table_store, "FORMAT_VERSION", table_store.FORMAT_VERSION + 1)
    assert table_key(spec, robot, step, PHASES) != key


def test_a_changed_robot_rebuilds_into_its_own_file(tmp_path, spec, step, robot, builds):
    cached_table(spec, robot, tmp_path, step, PHASES)
    longer = dataclasses.replace(robot, body_length_mm=robot.body_length_mm + 1.0)
    _, how = cached_table(spec, longer, tmp_path, step, PHASES)
    assert how == "built" and len(builds) == 2
    assert len(list(tmp_path.glob("*.npz"))) == 2
    # the same body under another name (a fleet's robot) is not a change: its file loads
    _, how = cached_table(spec, dataclasses.replace(robot, name="alpha"), tmp_path, step,
                          PHASES)
    assert how == "loaded" and len(builds) == 2


def _store(tmp_path, spec, step, robot, small) -> Path:
    key = table_key(spec, robot, step, PHASES)
    path = table_path(tmp_path, GAIT, key)
    save_table(path, small, key, chain_timing(GAIT, robot))
    return path


def _rewrite(path: Path, drop: str = "", **arrays) -> None:
    with np.load(path, allow_pickle=False) as f:
        content = {k: f[k] for k in f.files if k != drop}
    content.update(arrays)
    with path.open("wb") as out:
        np.savez(out, **content)


BAD = {
    "garbage": lambda p: p.write_bytes(b"not a zip file at all"),
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "empty": lambda p: p.write_bytes(b""),
    "wrong key": lambda p: _rewrite(p, key=np.array("f" * 64)),
    "another gait": lambda p: _rewrite(p, gait=np.array("tip")),
    "missing array": lambda p: _rewrite(p, drop="fit_error_mm"),
    "short q": lambda p: _rewrite(p, q_rad=np.zeros((3, PHASES - 1, 12))),
    "float32": lambda p: _rewrite(p, q_rad=np.zeros((3, PHASES, 12), np.float32)),
    "nan": lambda p: _rewrite(p, q_rad=np.full((3, PHASES, 12), np.nan)),
    "other grid": lambda p: _rewrite(p, params=np.array([-1.0, 0.0, 1.0])),
    "pickled key": lambda p: _rewrite(p, key=np.array([{"k": 1}], dtype=object)),
    "no timing": lambda p: _rewrite(p, drop="timing"),
    "timing not JSON": lambda p: _rewrite(p, timing=np.array("{period_s: 5")),
    "timing without a field": lambda p: _rewrite(p, timing=np.array('{"period_s": 5.0}')),
    "timing nan": lambda p: _rewrite(p, timing=_timing_with(p, period_s=float("nan"))),
    "another gait's timing": lambda p: _rewrite(p, timing=_timing_with(p, gait="tip")),
}


def _timing_with(path: Path, **changes) -> np.ndarray:
    """The file's timing with ``changes`` to its fields."""
    with np.load(path, allow_pickle=False) as f:
        doc = json.loads(str(f["timing"]))
    return np.array(json.dumps({**doc, **changes}))


@pytest.mark.parametrize("damage", list(BAD))
def test_a_bad_file_is_rebuilt_with_a_warning_never_used(tmp_path, capsys, damage, spec, step,
                                                         robot, small, builds):
    path = _store(tmp_path, spec, step, robot, small)
    BAD[damage](path)
    key = table_key(spec, robot, step, PHASES)
    loaded, why = load_table(path, key, spec, robot, step, PHASES)
    assert loaded is None and why not in ("loaded", "absent")
    table, how = cached_table(spec, robot, tmp_path, step, PHASES)
    assert how == "rebuilt" and len(builds) == 1
    _same(table, small)
    err = capsys.readouterr().err
    assert str(path) in err and "rebuilding" in err and why in err
    again, how = cached_table(spec, robot, tmp_path, step, PHASES)  # the file was written again
    assert how == "loaded" and len(builds) == 1
    _same(again, small)


def test_the_write_is_atomic(tmp_path, monkeypatch, spec, step, robot, small):
    key = table_key(spec, robot, step, PHASES)
    path = table_path(tmp_path, GAIT, key)
    seen: list[list[str]] = []
    replace = os.replace

    def watching(src, dst):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        assert Path(dst) == path and Path(src).parent == tmp_path
        replace(src, dst)

    monkeypatch.setattr(table_store.os, "replace", watching)
    save_table(path, small, key, chain_timing(GAIT, robot))
    (before,) = seen
    assert len(before) == 1 and before[0] != path.name, "written under the final name"
    assert before[0].startswith(f".{path.stem}.") and before[0].endswith(".tmp")
    assert [p.name for p in tmp_path.iterdir()] == [path.name]

    path.unlink()

    def failing(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(table_store.np, "savez", failing)
    with pytest.raises(OSError):
        save_table(path, small, key, chain_timing(GAIT, robot))
    assert list(tmp_path.iterdir()) == [], "a failed write leaves no file, whole or partial"


def test_a_folder_that_cannot_be_written_is_a_warning(tmp_path, capsys, spec, step, robot,
                                                      small, builds):
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file where the folder should be
    table, how = cached_table(spec, robot, blocked / "tables", step, PHASES)
    assert how == "built"
    _same(table, small)
    assert "cannot be written" in capsys.readouterr().err


def test_tables_for_passes_the_folder_through(tmp_path, monkeypatch, robot, small):
    calls = []

    def cached(spec, robot_, cache, *rest, **options):
        calls.append((spec.name, cache))
        return small, "loaded"

    monkeypatch.setattr(table_store, "cached_table", cached)
    out = tables_for(robot, [GAIT], cache=tmp_path)
    assert calls == [(GAIT, tmp_path)] and out[GAIT] is small


def test_a_table_another_process_builds_is_waited_for_and_loaded_not_built_again(
        tmp_path, spec, step, robot, small, builds):
    """The build lock is an flock on a file of its own: a second open of it conflicts as a
    second process's would, so the test holds it as the other process."""
    path = table_path(tmp_path, GAIT, table_key(spec, robot, step, PHASES))
    got: list[tuple[JointTable, str]] = []
    with _build_lock(path, wait=True):
        with pytest.raises(TableBeingBuilt):
            cached_table(spec, robot, tmp_path, step, PHASES, wait=False)
        waiter = threading.Thread(
            target=lambda: got.append(cached_table(spec, robot, tmp_path, step, PHASES)))
        waiter.start()
        waiter.join(0.5)
        assert waiter.is_alive() and not got, "the build must wait for the lock"
        save_table(path, small, table_key(spec, robot, step, PHASES), chain_timing(GAIT, robot))
    waiter.join(30.0)
    assert got and got[0][1] == "loaded" and builds == [], "built again after the other"
    _same(got[0][0], small)


def test_tables_for_builds_first_what_no_other_process_is_building(tmp_path, monkeypatch,
                                                                   robot, small):
    order: list[str] = []

    def build(spec, robot_, param_step=None, phases=100):
        order.append(spec.name)
        return small

    monkeypatch.setattr(table_store, "build_table", build)
    tip = table_path(tmp_path, "tip", table_key(get_gait("tip"), robot, None, 100))
    release = threading.Event()

    def other_process() -> None:  # holds the tip table's lock, then leaves it unbuilt
        with _build_lock(tip, wait=True):
            held.set()
            release.wait(30.0)

    held = threading.Event()
    other = threading.Thread(target=other_process)
    other.start()
    assert held.wait(10.0)
    threading.Timer(0.3, release.set).start()
    out = tables_for(robot, ["tip", GAIT], cache=tmp_path)
    other.join(10.0)
    assert order == [GAIT, "tip"], "the free table first, then the one that was held"
    assert list(out) == ["tip", GAIT]


def test_a_loaded_table_brings_its_timing_and_none_is_derived(tmp_path, monkeypatch, spec,
                                                                step, robot, small, builds):
    """A daemon started on stored tables derives no timing (seconds of CPU a gait): the
    file keeps the timing the table was built at, field for field."""
    built = chain_timing(GAIT, robot)
    cached_table(spec, robot, tmp_path, step, PHASES)
    monkeypatch.setattr(timing, "_TIMINGS", {})  # a new process: nothing known yet

    def derive(*args, **kwargs):
        raise AssertionError("a timing was derived although the table brought one")

    monkeypatch.setattr(timing, "derive_timing", derive)
    _, how = cached_table(spec, robot, tmp_path, step, PHASES)
    assert how == "loaded"
    assert chain_timing(GAIT, robot) == built
    assert timing_to_json(chain_timing(GAIT, robot)) == timing_to_json(built)
    # the same description under a fleet's name: the same timing, none derived
    assert chain_timing(GAIT, dataclasses.replace(robot, name="alpha")) == built
    with pytest.raises(AssertionError, match="derived"):  # another gait's: none was stored
        chain_timing("tip", robot)
    slower = dataclasses.replace(robot, control_rate_hz=robot.control_rate_hz / 2.0)
    with pytest.raises(AssertionError, match="derived"):  # another description's: none
        chain_timing(GAIT, slower)
