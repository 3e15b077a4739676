"""Configuration edge for the planner: occupancy maps, scenarios and control-to-action maps.

Files are read here, once, and handed to ``planner``/``gaits`` as parsed data.

- Occupancy map: ROS map_server YAML; its ``image`` (PGM or PNG) is relative to the YAML.
  The image is decoded as map_server's image library decodes it: a palette image becomes its
  palette colours (and its transparency, alpha), a 16-bit image keeps 16-bit samples, a
  bilevel image is black and white; the values follow :mod:`planner.world`.
- Scenario: ``scenarios/NAME.scenario.yaml`` (or a path); its ``map`` is relative to it.
- Control-to-action maps (``--maps``): a JSON file with both gaits
  (``snakectl.control_to_action_maps/1``), or a directory holding ``tip.json`` and
  ``rectilinear.json`` (each ``snakectl.control_to_action_map/1``). Default: the maps of
  the world the simulated robot runs in by default (:data:`DEFAULT_WORLD`, the rigid-body
  world): ``maps/mujoco.json`` (``make maps-mujoco``; the articulated shape-centric model's
  are ``maps/articulated.json``, ``make maps``), both at the robot's timing;
  ``maps/paper_gazebo.json`` is the paper's Gazebo regression, for comparison.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from gaits.maps import ControlToActionMap, ControlToActionMapError, GaitMaps
from planner.errors import OccupancyMapError
from planner.world import (
    FleetScenario,
    OccupancyGrid,
    Scenario,
    check_map_meta,
    grid_from_map_server,
)
from sim.world import DEFAULT_WORLD
from snakectl.config import REPO_ROOT, WORLD_MAP_FILES

SCENARIO_DIR = REPO_ROOT / "scenarios"
#: the maps of the world the simulated robot runs in by default
DEFAULT_MAPS = WORLD_MAP_FILES[DEFAULT_WORLD]


def _yaml(path: Path) -> Any:
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise OccupancyMapError("file", str(path), f"cannot be read ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise OccupancyMapError("file", str(path), f"is not valid YAML ({exc})") from None


#: Pillow modes map_server's decoder sees as they are: grey, grey + alpha, colour, + alpha
_DIRECT_MODES = ("L", "LA", "RGB", "RGBA")
#: Pillow's 16-bit grey modes (PNG, and PGM with maxval > 255, which Pillow scales to 65535)
_SIXTEEN_BIT_MODES = ("I", "I;16", "I;16B", "I;16L")


def decode_map_image(im: Any, source: str | None = None) -> tuple[np.ndarray, float]:
    """A Pillow image as (samples H×W or H×W×C, the sample value of white).

    Palette images are expanded to their colours (RGBA when the palette has transparency),
    never read as indices; a colour key (``transparency``) becomes alpha.

    Raises:
        OccupancyMapError: a 16-bit image holds samples above 65535.
    """
    if im.mode in _SIXTEEN_BIT_MODES:
        img = np.asarray(im, dtype=np.int64)
        if img.size and (img.min() < 0 or img.max() > 65535):
            raise OccupancyMapError("image", f"{im.mode} samples in [{img.min()}, {img.max()}]",
                                    "must be 16-bit (0..65535)", source)
        return img.astype(np.uint16), 65535.0
    if im.mode == "1":
        return np.asarray(im.convert("L")), 255.0
    has_alpha = "transparency" in im.info or im.mode in ("LA", "PA", "RGBA", "La", "RGBa")
    if im.mode not in _DIRECT_MODES or "transparency" in im.info:
        im = im.convert("RGBA" if has_alpha else "RGB")
    return np.asarray(im), 255.0


def load_occupancy_map(path: str | os.PathLike[str]) -> OccupancyGrid:
    """Read a map_server YAML and its image.

    Raises:
        OccupancyMapError: missing file, bad YAML, bad key, unreadable image.
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    meta = _yaml(p)
    if not isinstance(meta, dict) or not isinstance(meta.get("image"), str):
        raise OccupancyMapError("image", meta.get("image") if isinstance(meta, dict) else meta,
                                "must name the map image (PGM or PNG)", str(p))
    check_map_meta(meta, str(p))  # the YAML's own faults first, before the image
    img_path = p.parent / meta["image"]
    try:
        with Image.open(img_path) as im:
            img, white = decode_map_image(im, str(p))
    except OccupancyMapError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as exc:  # Pillow's own
        raise OccupancyMapError("image", str(img_path), f"cannot be read as PGM/PNG ({exc})",
                                str(p)) from None
    return grid_from_map_server(meta, img, name=p.stem, source=str(p), max_value=white)


def _named(name_or_path: str, suffix: str) -> Path:
    """A YAML file's path as given, else ``scenarios/NAME<suffix>``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    return SCENARIO_DIR / f"{name_or_path}{suffix}"


def _names(suffix: str) -> list[str]:
    return sorted(q.name.removesuffix(suffix) for q in SCENARIO_DIR.glob(f"*{suffix}"))


def scenario_path(name_or_path: str) -> Path:
    return _named(name_or_path, ".scenario.yaml")


def scenario_names() -> list[str]:
    return _names(".scenario.yaml")


def load_scenario(name_or_path: str) -> tuple[Scenario, OccupancyGrid]:
    """A scenario by name (``scenarios/NAME.scenario.yaml``) or path, and its map."""
    p = scenario_path(name_or_path)
    if not p.exists():
        raise OccupancyMapError("scenario", name_or_path,
                                f"no such scenario; known: {', '.join(scenario_names())}")
    sc = Scenario.from_mapping(_yaml(p), source=str(p))
    return sc, load_occupancy_map(p.parent / sc.map_file)


def fleet_scenario_path(name_or_path: str) -> Path:
    return _named(name_or_path, ".fleet.yaml")


def fleet_scenario_names() -> list[str]:
    return _names(".fleet.yaml")


def load_fleet_scenario(name_or_path: str) -> tuple[FleetScenario, OccupancyGrid]:
    """A fleet scenario by name (``scenarios/NAME.fleet.yaml``) or path, and its map."""
    p = fleet_scenario_path(name_or_path)
    if not p.exists():
        raise OccupancyMapError("fleet scenario", name_or_path, "no such fleet scenario; "
                                f"known: {', '.join(fleet_scenario_names())}")
    sc = FleetScenario.from_mapping(_yaml(p), source=str(p))
    return sc, load_occupancy_map(p.parent / sc.map_file)


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ControlToActionMapError("file", str(path),
                                      f"cannot be read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ControlToActionMapError("file", str(path), f"is not valid JSON ({exc})") from None


def load_gait_maps(path: str | os.PathLike[str] | None = None) -> GaitMaps:
    """Control-to-action maps from a set file or a directory (see the module docstring)."""
    p = Path(path) if path else DEFAULT_MAPS
    if p.is_dir():
        tip = ControlToActionMap.from_mapping(_json(p / "tip.json"), str(p / "tip.json"))
        rl = ControlToActionMap.from_mapping(_json(p / "rectilinear.json"),
                                             str(p / "rectilinear.json"))
        return GaitMaps.of(tip, rl, str(p))
    return GaitMaps.from_mapping(_json(p), str(p))
