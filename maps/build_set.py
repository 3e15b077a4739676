"""Build ``maps/MODEL.json``: the map set the simulated robot plans and tracks with in a world.

It is the two sweeps of one body model put into one map set: ``maps/tip_MODEL.json`` and
``maps/rectilinear_MODEL.json``, made by ``snakectl sweep tip|rectilinear --model MODEL``
(the same joints, the joint smoother's steady command, what the drives are asked to reach).
``articulated``: the 13-link shape-centric chain (``make maps``); ``mujoco``: 13 rigid links
with Coulomb contact (``make maps-mujoco``; ``snakectl scenario --world mujoco`` plans with
it by default). The maps of the other turning gaits (``maps/omega_MODEL.json``, …, made by
``snakectl sweep omega --model MODEL`` and so on) join the set where they exist: the
planner turns with them when the robot's gaits name them (``make maps-mujoco`` sweeps them
all in the MuJoCo world).

    python maps/build_set.py MODEL [MAPS_DIR]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gaits.maps import OTHER_TURNING_GAITS, SET_SCHEMA, GaitMaps
from gaits.names import MAPPED_GAITS


def build(folder: Path, model: str) -> dict:
    doc = {"schema": SET_SCHEMA}
    for gait in MAPPED_GAITS:
        doc[gait] = json.loads((folder / f"{gait}_{model}.json").read_text(encoding="utf-8"))
    for gait in OTHER_TURNING_GAITS:
        path = folder / f"{gait}_{model}.json"
        if path.exists():
            doc[gait] = json.loads(path.read_text(encoding="utf-8"))
    GaitMaps.from_mapping(doc, f"{model} map set")  # it must load as the planner loads it
    return doc


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        sys.exit(__doc__)
    model = sys.argv[1]
    folder = Path(sys.argv[2] if len(sys.argv) > 2 else Path(__file__).parent)
    out = folder / f"{model}.json"
    out.write_text(json.dumps(build(folder, model), indent=1) + "\n", encoding="utf-8")
    print(f"map set: {out}")
