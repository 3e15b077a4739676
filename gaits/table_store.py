"""Joint tables kept on disk: built once, loaded on every later start; and the tables a
gait engine is given (:func:`tables_for`: built in this process, or from a cache folder).

A table (:func:`gaits.table.build_table`) is a pure function of its inputs, so a file is
named and checked by a hash of all of them (:func:`table_key`): the robot description (every
field value), the gait's spec (its parameters and the names of its functions), the grid
(``param_step``, ``phases``), the source of every ``.py`` file of the :mod:`gaits` package
(any change to the fitting code gives every table a new key), the numpy and scipy versions
the fit ran on, and :data:`FORMAT_VERSION`. Beside the table the file keeps the gait's
timing the table was built at (:func:`gaits.timing.chain_timing`, derived from the same
inputs): loading the table gives this process that timing too
(:func:`gaits.timing.remember_timing`), so a daemon started on stored tables derives none —
about two seconds of CPU per gait here, more on a robot's computer.

A file is ``<gait>-<key[:16]>.npz`` in the cache folder, written to a temporary file in the
same folder (``.<gait>-<key[:16]>.<random>.tmp``) and renamed over the final name: a reader
sees a whole file or none. Loading (``allow_pickle=False``) checks the full key stored in
the file, the grid, every array's shape and dtype and that every value is finite; a file
that fails any check, or cannot be read, is rebuilt and written again, with a warning on
stderr naming the file and why. A cache folder that cannot be written is a warning too: the
built table is used, never a file that does not match.

Processes that start together on one cache folder (the daemon and a simulator, the test
workers) build each table once: a build holds an exclusive lock on ``.<gait>-<key[:16]>.lock``
in the folder (``flock``, released when the process ends, however it ends), and a process that
finds a table being built builds another it also needs first, then waits for the file and
loads it (:func:`tables_for`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import hashlib
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Iterable, Iterator
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from gaits.names import MAPPED_GAITS, Gait
from gaits.registry import GaitSpec, get_gait
from gaits.robot import Robot
from gaits.table import JointTable, build_table, table_grid
from gaits.timing import (
    LIMIT_FRACTION,
    GaitTiming,
    chain_timing,
    remember_timing,
    timing_from_json,
    timing_to_json,
)

#: the layout of a stored table; a new layout gives every table a new key (2: the timing)
FORMAT_VERSION = 2


@functools.cache
def code_digest() -> str:
    """SHA-256 of the :mod:`gaits` package's ``.py`` files (names and contents, sorted)."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _plain(value: Any) -> Any:
    """A value as JSON can write it exactly (floats by repr, callables by qualified name)."""
    if isinstance(value, Enum):
        return _plain(value.value)
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float):
        return repr(value)  # every bit of the value; JSON has no nan or inf
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if callable(value):
        return f"{getattr(value, '__module__', '?')}.{getattr(value, '__qualname__', repr(value))}"
    raise TypeError(f"cannot key a {type(value).__name__}")


def _spec_fields(spec: GaitSpec) -> dict[str, Any]:
    return {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}


def table_key(spec: GaitSpec, robot: Robot, param_step: float | None, phases: int) -> str:
    """The hex SHA-256 of every input of ``build_table(spec, robot, param_step, phases)``."""
    import scipy

    inputs = {
        "format": FORMAT_VERSION,
        "robot": dataclasses.asdict(robot.unnamed()),
        "gait": _spec_fields(spec),
        "param_step": param_step,
        "phases": phases,
        "code": code_digest(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
    text = json.dumps(_plain(inputs), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def table_path(cache: Path, gait: str, key: str) -> Path:
    """The file of a table in the cache folder."""
    return cache / f"{gait}-{key[:16]}.npz"


def _warn(path: Path, why: str) -> None:
    print(f"snakectl: joint table {path}: {why}", file=sys.stderr, flush=True)


def load_table(path: Path, key: str, spec: GaitSpec, robot: Robot,
               param_step: float | None, phases: int) -> tuple[JointTable | None, str]:
    """The table stored at ``path`` if it is whole and matches, else None and the reason
    (``"absent"`` when there is no file). A table loaded brings its gait's timing into
    this process (:func:`gaits.timing.remember_timing`)."""
    if not path.exists():
        return None, "absent"
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {name: f[name] for name in ("key", "gait", "params", "q_rad",
                                                 "fit_error_mm", "timing")}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    stored_key = arrays["key"]
    if stored_key.shape != () or stored_key.dtype.kind != "U" or str(stored_key) != key:
        return None, "its key does not match the inputs"
    if arrays["gait"].shape != () or str(arrays["gait"]) != spec.name:
        return None, "it is another gait's table"
    stored_timing = arrays["timing"]
    if stored_timing.shape != () or stored_timing.dtype.kind != "U":
        return None, "its timing is not text"
    try:
        timing = timing_from_json(str(stored_timing))
    except ValueError as exc:
        return None, f"its timing is unreadable ({exc})"
    if timing.gait != spec.name or timing.fraction != LIMIT_FRACTION:
        return None, "its timing is another gait's or at another limit fraction"
    grid = table_grid(spec, param_step)
    shapes = {"params": grid.shape, "q_rad": (grid.size, phases, robot.joint_count),
              "fit_error_mm": (grid.size, phases)}
    for name, shape in shapes.items():
        a = arrays[name]
        if a.dtype != np.float64 or a.shape != shape:
            return None, f"{name} is {a.dtype} {a.shape}, not float64 {shape}"
        if not np.all(np.isfinite(a)):
            return None, f"{name} has values that are not finite"
    if not np.array_equal(arrays["params"], grid):
        return None, "its parameter grid is not the gait's"
    remember_timing(timing, robot)
    return JointTable(spec.name, arrays["params"], arrays["q_rad"],
                      arrays["fit_error_mm"]), "loaded"


def save_table(path: Path, table: JointTable, key: str, timing: GaitTiming) -> None:
    """Write ``table`` and its gait's ``timing`` at ``path`` atomically (a temporary file in
    the same folder, renamed).

    Raises:
        OSError: the folder cannot be made or written (no file is left under either name).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as out:
            np.savez(out, key=np.array(key), gait=np.array(table.gait), params=table.params,
                     q_rad=table.q_rad, fit_error_mm=table.fit_error_mm,
                     timing=np.array(timing_to_json(timing)))
            out.flush()
            os.fsync(out.fileno())
        os.chmod(tmp, 0o644)  # not secret; readable by the daemon whoever built it
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class TableBeingBuilt(Exception):
    """Another process holds the build lock of a table a caller would not wait for."""


@contextlib.contextmanager
def _build_lock(path: Path, wait: bool) -> Iterator[None]:
    """Hold the build lock of the table file ``path`` (a lock file beside it; a folder that
    cannot be written has no lock: the build goes on without one, as the file will not be
    written either).

    Raises:
        TableBeingBuilt: ``wait`` is false and another process holds the lock.
    """
    lock = path.with_name(f".{path.stem}.lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT, 0o644)
    except OSError:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise TableBeingBuilt(str(path)) from None
        yield
    finally:
        os.close(fd)  # releases the lock


def cached_table(spec: GaitSpec, robot: Robot, cache: Path, param_step: float | None = None,
                 phases: int = 100, *, wait: bool = True) -> tuple[JointTable, str]:
    """The table of ``spec`` from the cache folder, or built and stored there.

    Returns the table and what was done: ``"loaded"``, ``"built"`` (no file) or
    ``"rebuilt"`` (a file that did not match or could not be read: warned on stderr).
    A file that cannot be written is warned about; the built table is returned all the same.
    A table another process is building is waited for and loaded.

    Raises:
        TableBeingBuilt: ``wait`` is false and another process is building the table.
    """
    key = table_key(spec, robot, param_step, phases)
    path = table_path(cache, spec.name, key)
    table, why = load_table(path, key, spec, robot, param_step, phases)
    if table is not None:
        return table, "loaded"
    with _build_lock(path, wait):
        table, why_now = load_table(path, key, spec, robot, param_step, phases)
        if table is not None:  # built by the process that held the lock
            return table, "loaded"
        if why_now != "absent":
            _warn(path, f"{why_now}; rebuilding it")
        table = build_table(spec, robot, param_step, phases)
        try:
            save_table(path, table, key, chain_timing(spec.name, robot))
        except OSError as exc:
            _warn(path, f"cannot be written ({exc.strerror or exc}); the table is used unsaved")
    return table, "built" if why == "absent" else "rebuilt"


#: the tables this process has, by gait, robot and cache folder
_TABLES: dict[tuple[str, Robot, Path | None], JointTable] = {}


def table_for(gait: str, robot: Robot, cache: Path | None = None, *,
              wait: bool = True) -> JointTable:
    """The default table of a gait for a robot, built once per process; with a ``cache``
    folder, loaded from it when a matching file is there, else built and stored there
    (:func:`cached_table`).

    Raises:
        TableBeingBuilt: ``wait`` is false and another process is building the table.
    """
    key = (gait, robot, cache)
    table = _TABLES.get(key)
    if table is None:
        table = (build_table(get_gait(gait), robot) if cache is None
                 else cached_table(get_gait(gait), robot, cache, wait=wait)[0])
        table = _TABLES.setdefault(key, table)
    return table


def tables_for(robot: Robot, gaits: Iterable[Gait] = MAPPED_GAITS,
               cache: Path | None = None) -> dict[Gait, JointTable]:
    """The default tables of ``gaits`` for a robot (:func:`table_for`, so built once per
    process): what a gait engine is given. By default the gaits with maps, the ones the
    daemon tracks plans with (:data:`gaits.names.MAPPED_GAITS`; each table takes a few
    seconds); pass :data:`gaits.names.GAITS` for every gait. ``cache``: a folder the tables
    are kept in across processes (None: built in this one); a table another process is
    building is left to it while this one builds the others, then loaded."""
    wanted = list(gaits)
    got: dict[Gait, JointTable] = {}
    if cache is not None:
        for g in wanted:
            with contextlib.suppress(TableBeingBuilt):
                got[g] = table_for(g, robot, cache, wait=False)
    return {g: got[g] if g in got else table_for(g, robot, cache) for g in wanted}
