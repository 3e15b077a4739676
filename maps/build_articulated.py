"""Build ``maps/articulated.json``: the maps the simulated robot plans and tracks with.

It is the two sweeps of the articulated model (``maps/tip_articulated.json`` and
``maps/rectilinear_articulated.json``, made by ``snakectl sweep tip|rectilinear --model
articulated``: the 13-link chain moved by the joint smoother's steady command, what the
drives are asked to reach) put into one map set. ``make maps`` runs the sweeps and this.

    python maps/build_articulated.py [MAPS_DIR]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gaits.maps import SET_SCHEMA, GaitMaps


def build(folder: Path) -> dict:
    doc = {"schema": SET_SCHEMA}
    for gait in ("tip", "rectilinear"):
        doc[gait] = json.loads((folder / f"{gait}_articulated.json").read_text(encoding="utf-8"))
    GaitMaps.from_mapping(doc, "articulated map set")  # it must load as the planner loads it
    return doc


if __name__ == "__main__":
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent)
    out = folder / "articulated.json"
    out.write_text(json.dumps(build(folder), indent=1) + "\n", encoding="utf-8")
    print(f"map set: {out}")
