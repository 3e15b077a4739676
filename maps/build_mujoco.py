"""Build ``maps/mujoco.json``: the maps the simulated robot plans with in the rigid-body world.

The two sweeps of the MuJoCo world (``maps/tip_mujoco.json`` and
``maps/rectilinear_mujoco.json``, made by ``snakectl sweep tip|rectilinear --model mujoco``:
the same joints as the articulated model, the joint smoother's steady command, driving
13 rigid links with Coulomb contact) put into one map set, as
``maps/build_articulated.py`` does for the articulated model. ``make maps-mujoco`` runs the
sweeps and this. ``snakectl scenario --world mujoco`` plans with it by default.

    python maps/build_mujoco.py [MAPS_DIR]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gaits.maps import SET_SCHEMA, GaitMaps


def build(folder: Path) -> dict:
    doc = {"schema": SET_SCHEMA}
    for gait in ("tip", "rectilinear"):
        doc[gait] = json.loads((folder / f"{gait}_mujoco.json").read_text(encoding="utf-8"))
    GaitMaps.from_mapping(doc, "mujoco map set")  # it must load as the planner loads it
    return doc


if __name__ == "__main__":
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent)
    out = folder / "mujoco.json"
    out.write_text(json.dumps(build(folder), indent=1) + "\n", encoding="utf-8")
    print(f"map set: {out}")
