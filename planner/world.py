"""Occupancy maps (ROS map_server format) and scenarios, from parsed data.

:func:`grid_from_map_server` takes the parsed map YAML (``image``, ``resolution`` m/px,
``origin`` [x m, y m, yaw rad], ``negate``, ``occupied_thresh``, ``free_thresh``, optional
``mode``) and the decoded image as an array, and gives each pixel the value map_server gives
it (nav_msgs/OccupancyGrid: 0 free, 100 occupied, 1…99 in between, -1 unknown).

The rules are nav2_map_server's (``map_io.cpp`` as released for ROS 2 Humble, which keeps the
ROS 1 map_server format and its documented value interpretation):

- lightness = mean of the pixel's R, G, B on [0, 1] (a grey pixel is R = G = B; a palette
  pixel is its palette colour, never its index; 16-bit samples keep their precision); in
  ``trinary`` mode an image with alpha averages alpha in as a fourth channel;
- p = 1 − lightness, or p = lightness with ``negate``;
- ``trinary``: 100 if p > occupied_thresh, 0 if p < free_thresh, else -1;
- ``scale``: -1 if the pixel is at all transparent, else 100 / 0 as in trinary, else
  rint(100 (p − free_thresh) / (occupied_thresh − free_thresh));
- ``raw``: round(255 · lightness) when in [0, 100], else -1 (``negate`` is not applied).

The planner is binary: a cell is free when its value is 0 (``trinary``, ``scale``) or, in
``raw`` mode, when it lies in [0, 100 · free_thresh]; occupied, in-between and unknown cells
block. Image row 0 is the top of the map; the origin is the lower-left pixel's corner. The
planner works in mm. Opening the files is the caller's business (``snakectl.mapfiles``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import OccupancyMapError

MAX_CELLS = 16_000_000


@dataclass(frozen=True)
class OccupancyGrid:
    """Boolean grid ``blocked[iy, ix]`` (iy = 0 at the bottom), cell size and origin in mm."""

    blocked: np.ndarray
    resolution_mm: float
    origin_mm: tuple[float, float]
    name: str = "map"
    #: map_server's value of each cell (int8: 0 free … 100 occupied, -1 unknown), same
    #: orientation as ``blocked``; None for a grid not read from a map_server image
    occupancy: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the mapped area."""
        h, w = self.blocked.shape
        x0, y0 = self.origin_mm
        return x0, x0 + w * self.resolution_mm, y0, y0 + h * self.resolution_mm

    def cell_of(self, x_mm: float, y_mm: float) -> tuple[int, int]:
        """(iy, ix) of the cell containing the point (may lie outside the grid)."""
        x0, y0 = self.origin_mm
        return (math.floor((y_mm - y0) / self.resolution_mm),
                math.floor((x_mm - x0) / self.resolution_mm))

    def centre_of(self, iy: int, ix: int) -> tuple[float, float]:
        x0, y0 = self.origin_mm
        return x0 + (ix + 0.5) * self.resolution_mm, y0 + (iy + 0.5) * self.resolution_mm

    def is_blocked_point(self, x_mm: float, y_mm: float) -> bool:
        """True if the point is in a blocked or unknown cell, or off the map."""
        iy, ix = self.cell_of(x_mm, y_mm)
        h, w = self.blocked.shape
        return not (0 <= iy < h and 0 <= ix < w) or bool(self.blocked[iy, ix])


def _num(data: Mapping[str, Any], key: str, lo: float, hi: float, source: str | None,
         open_lo: bool = False) -> float:
    v = data.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise OccupancyMapError(key, v, "must be a finite number", source)
    if (v <= lo if open_lo else v < lo) or v > hi:
        raise OccupancyMapError(key, v, f"must lie in {'(' if open_lo else '['}{lo:g}, {hi:g}]",
                                source)
    return float(v)


def check_map_meta(meta: Any, source: str | None = None
                   ) -> tuple[float, list[float], bool, float, float, str]:
    """Check a map_server YAML mapping; return (resolution m, origin, negate, occupied_thresh,
    free_thresh, mode).

    Raises:
        OccupancyMapError: naming the key, the value and the rule.
    """
    if not isinstance(meta, Mapping):
        raise OccupancyMapError("map yaml", type(meta).__name__, "must be a mapping", source)
    for key in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        if key not in meta:
            raise OccupancyMapError(key, None, "is required (ROS map_server format)", source)
    res_m = _num(meta, "resolution", 0.0, 10.0, source, open_lo=True)
    origin = meta["origin"]
    if (not isinstance(origin, list | tuple) or len(origin) != 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool)
                       and math.isfinite(v) for v in origin)):
        raise OccupancyMapError("origin", origin, "must be [x_m, y_m, yaw_rad], finite", source)
    if abs(float(origin[2])) > 1e-9:
        raise OccupancyMapError("origin[2]", origin[2], "a rotated map (yaw != 0) is not "
                                "supported", source)
    negate = meta["negate"]
    if negate not in (0, 1, True, False):
        raise OccupancyMapError("negate", negate, "must be 0 or 1", source)
    occ = _num(meta, "occupied_thresh", 0.0, 1.0, source)
    free = _num(meta, "free_thresh", 0.0, 1.0, source)
    if free > occ:
        raise OccupancyMapError("free_thresh", free, f"must not exceed occupied_thresh {occ:g}",
                                source)
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise OccupancyMapError("mode", mode, "must be 'trinary', 'scale' or 'raw'", source)
    return res_m, list(origin), bool(negate), occ, free, mode


#: image channels as map_server sees them: grey, grey + alpha, colour, colour + alpha
_CHANNELS = {1: "L", 2: "LA", 3: "RGB", 4: "RGBA"}


def _full_scale(img: np.ndarray, max_value: float | None, source: str | None) -> float:
    if max_value is None:
        if img.dtype == np.uint8:
            return 255.0
        if img.dtype == np.uint16:
            return 65535.0
        raise OccupancyMapError("image", f"dtype {img.dtype}", "needs max_value (the sample "
                                "value of white) unless it is uint8 or uint16", source)
    if not (math.isfinite(max_value) and max_value > 0):
        raise OccupancyMapError("max_value", max_value, "must be a positive number", source)
    return float(max_value)


def map_server_values(image: np.ndarray, *, negate: bool, occupied_thresh: float,
                      free_thresh: float, mode: str = "trinary",
                      max_value: float | None = None, source: str | None = None
                      ) -> np.ndarray:
    """map_server's value of every pixel (int8, image orientation: row 0 at the top).

    ``image`` is H×W (grey) or H×W×C with C = 1 (L), 2 (LA), 3 (RGB), 4 (RGBA), samples in
    [0, ``max_value``] (default 255 for uint8, 65535 for uint16). A palette image must be
    expanded to its colours first. The rules are in the module docstring.

    Raises:
        OccupancyMapError: the image has a shape or samples map_server cannot read.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if (img.ndim != 3 or img.shape[2] not in _CHANNELS or img.shape[0] * img.shape[1] == 0
            or img.shape[0] * img.shape[1] > MAX_CELLS):
        raise OccupancyMapError("image", f"shape {np.asarray(image).shape}",
                                "must be a non-empty H×W or H×W×C image (C = 1, 2, 3 or 4) of "
                                f"at most {MAX_CELLS} pixels", source)
    top = _full_scale(img, max_value, source)
    if img.dtype.kind not in "uif" or (img.dtype.kind == "f" and not np.isfinite(img).all()):
        raise OccupancyMapError("image", f"dtype {img.dtype}", "must hold finite numbers",
                                source)
    if img.min() < 0 or img.max() > top:
        raise OccupancyMapError("image", f"samples in [{img.min()}, {img.max()}]",
                                f"must lie in [0, {top:g}]", source)
    # sums of samples, exact for integers (at most 4 · 65535), divided once
    acc: type[np.number[Any]] = (np.float64 if img.dtype.kind == "f" or top > 2**40
                                 else np.int32 if top <= 65535 else np.int64)
    n = img.shape[2]
    colour = (img[..., :3].sum(axis=2, dtype=acc) if n >= 3
              else img[..., 0].astype(acc) * 3)
    alpha = img[..., n - 1] if n in (2, 4) else None
    if mode == "trinary" and alpha is not None:
        lightness = (colour + alpha) / (4.0 * top)  # alpha averaged in, as a channel
    else:
        lightness = colour / (3.0 * top)
    del colour
    if mode == "raw":
        raw = np.floor(lightness * 255.0 + 0.5)  # std::round, lightness ≥ 0
        return np.where(raw <= 100.0, raw, -1.0).astype(np.int8)
    p = lightness if negate else np.subtract(1.0, lightness, out=lightness)
    out = np.full(p.shape, -1, np.int8)
    if mode == "scale":
        between = (p >= free_thresh) & (p <= occupied_thresh)
        span = max(occupied_thresh - free_thresh, 1e-300)
        out[between] = np.rint((p[between] - free_thresh) / span * 100.0)
    out[p < free_thresh] = 0
    out[p > occupied_thresh] = 100
    if mode == "scale" and alpha is not None:
        out[alpha < top] = -1  # any transparency is unknown
    return out


def grid_from_map_server(meta: Any, image: np.ndarray, name: str = "map",
                         source: str | None = None, max_value: float | None = None
                         ) -> OccupancyGrid:
    """Build the grid from a map_server YAML mapping and its decoded image (see
    :func:`map_server_values` for the image).

    Raises:
        OccupancyMapError: a required key is missing or out of range, or the image is unusable.
    """
    res_m, origin, negate, occ, free, mode = check_map_meta(meta, source)
    values = map_server_values(image, negate=negate, occupied_thresh=occ, free_thresh=free,
                               mode=mode, max_value=max_value, source=source)
    values = np.ascontiguousarray(values[::-1, :])  # image row 0 is the top of the map
    if mode == "raw":  # map_server gives raw values as they are; free_thresh makes them binary
        blocked = ~((values >= 0) & (values <= free * 100.0))
    else:  # occupied, in-between and unknown all block
        blocked = values != 0
    return OccupancyGrid(blocked, res_m * 1000.0,
                         (float(origin[0]) * 1000.0, float(origin[1]) * 1000.0), name, values)


@dataclass(frozen=True)
class Scenario:
    """A named task: the map file it uses, a start pose and a goal position (mm, deg)."""

    name: str
    map_file: str
    start: tuple[float, float, float]
    goal: tuple[float, float]
    description: str = ""

    @classmethod
    def from_mapping(cls, data: Any, source: str | None = None) -> Scenario:
        """``{name, map, start: {x_mm, y_mm, theta_deg}, goal: {x_mm, y_mm}, description}``."""
        if not isinstance(data, Mapping):
            raise OccupancyMapError("scenario", type(data).__name__, "must be a mapping", source)
        for key in ("name", "map"):
            if not isinstance(data.get(key), str) or not data.get(key):
                raise OccupancyMapError(key, data.get(key), "must be a non-empty string", source)
        start, goal = data.get("start"), data.get("goal")
        if not isinstance(start, Mapping):
            raise OccupancyMapError("start", start, "must be {x_mm, y_mm, theta_deg}", source)
        if not isinstance(goal, Mapping):
            raise OccupancyMapError("goal", goal, "must be {x_mm, y_mm}", source)
        sx, sy, sth = (_num(start, k, -1e9, 1e9, source) for k in ("x_mm", "y_mm", "theta_deg"))
        gx, gy = (_num(goal, k, -1e9, 1e9, source) for k in ("x_mm", "y_mm"))
        return cls(data["name"], data["map"], (sx, sy, sth), (gx, gy),
                   str(data.get("description", "")))


@dataclass(frozen=True)
class FleetTask:
    """One robot's task in a fleet scenario: its name, start pose and goal (mm, deg), and
    when it may start (simulated seconds after the fleet's start)."""

    robot: str
    start: tuple[float, float, float]
    goal: tuple[float, float]
    start_after_s: float = 0.0


@dataclass(frozen=True)
class FleetScenario:
    """Several robots on one map (``scenarios/NAME.fleet.yaml``): the map file, each robot's
    task, and the least distance two robots' bodies may come (``margin_mm``, their link
    rectangles)."""

    name: str
    map_file: str
    tasks: tuple[FleetTask, ...]
    margin_mm: float
    description: str = ""

    @classmethod
    def from_mapping(cls, data: Any, source: str | None = None) -> FleetScenario:
        """``{name, map, margin_mm, description, robots: [{name, start: {x_mm, y_mm,
        theta_deg}, goal: {x_mm, y_mm}, start_after_s}]}`` (``start_after_s`` optional, 0)."""
        if not isinstance(data, Mapping):
            raise OccupancyMapError("fleet scenario", type(data).__name__, "must be a mapping",
                                    source)
        for key in ("name", "map"):
            if not isinstance(data.get(key), str) or not data.get(key):
                raise OccupancyMapError(key, data.get(key), "must be a non-empty string", source)
        robots = data.get("robots")
        if not isinstance(robots, list) or not 2 <= len(robots) <= 31:
            raise OccupancyMapError("robots", robots, "must be a list of 2 to 31 robots", source)
        tasks = []
        for r in robots:
            if not isinstance(r, Mapping) or not isinstance(r.get("name"), str):
                raise OccupancyMapError("robots[]", r, "must be {name, start, goal}", source)
            one = Scenario.from_mapping({"name": r["name"], "map": data["map"],
                                         "start": r.get("start"), "goal": r.get("goal")},
                                        source)
            after = _num(r, "start_after_s", 0.0, 1e6, source) if "start_after_s" in r else 0.0
            tasks.append(FleetTask(one.name, one.start, one.goal, after))
        names = [t.robot for t in tasks]
        if len(set(names)) != len(names):
            raise OccupancyMapError("robots", names, "names must differ", source)
        return cls(data["name"], data["map"], tuple(tasks),
                   _num(data, "margin_mm", 0.0, 1e4, source),
                   str(data.get("description", "")))
