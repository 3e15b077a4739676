"""Occupancy maps (ROS map_server format) and scenarios, from parsed data.

:func:`grid_from_map_server` takes the parsed map YAML (``image``, ``resolution`` m/px,
``origin`` [x m, y m, yaw rad], ``negate``, ``occupied_thresh``, ``free_thresh``, optional
``mode``) and the decoded image as an array, and applies map_server's rules: occupancy
p = (255 − v)/255 (or v/255 with ``negate``), occupied when p > occupied_thresh, free when
p < free_thresh, unknown otherwise — and the planner treats unknown as occupied. Image row 0
is the top of the map; the origin is the lower-left pixel's corner. The planner works in mm.
Opening the files is the caller's business (``snakectl.mapfiles``).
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

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape  # type: ignore[return-value]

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


def grid_from_map_server(meta: Any, image: np.ndarray, name: str = "map",
                         source: str | None = None) -> OccupancyGrid:
    """Build the grid from a map_server YAML mapping and its decoded image (H×W or H×W×C).

    Raises:
        OccupancyMapError: a required key is missing or out of range, or the image is unusable.
    """
    # occupied and unknown both block, so only free_thresh matters here
    res_m, origin, negate, _occ, free, mode = check_map_meta(meta, source)
    img = np.asarray(image)
    if img.ndim == 3:  # map_server averages the colour channels, ignores alpha
        img = img[..., :3].mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
    if img.ndim != 2 or img.size == 0 or img.size > MAX_CELLS:
        raise OccupancyMapError("image", f"shape {np.asarray(image).shape}",
                                f"must be a non-empty 2-D image of at most {MAX_CELLS} pixels",
                                source)
    v = img.astype(float)
    if mode == "raw":
        blocked = ~((v >= 0) & (v <= free * 100.0))
    else:
        p = v / 255.0 if negate else (255.0 - v) / 255.0
        blocked = ~(p < free)  # occupied (p > occ) and unknown both block
    blocked = np.ascontiguousarray(blocked[::-1, :])  # image row 0 is the top of the map
    return OccupancyGrid(blocked, res_m * 1000.0,
                         (float(origin[0]) * 1000.0, float(origin[1]) * 1000.0), name)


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
        s = tuple(_num(start, k, -1e9, 1e9, source) for k in ("x_mm", "y_mm", "theta_deg"))
        g = tuple(_num(goal, k, -1e9, 1e9, source) for k in ("x_mm", "y_mm"))
        return cls(data["name"], data["map"], s, g,  # type: ignore[arg-type]
                   str(data.get("description", "")))
