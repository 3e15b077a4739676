"""Draw the four scenario maps (ROS map_server PGM + YAML) and their scenario files.

Run from the repository root: ``python scenarios/make_scenarios.py``. The maps are drawn in
mm on a 25 mm grid (walls 100 mm thick); free is 254, occupied 0, as map_server writes them.
The narrowest passages are 800 mm — one body length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

RES_MM = 25.0
HERE = Path(__file__).resolve().parent


class Canvas:
    def __init__(self, w_mm: float, h_mm: float) -> None:
        self.occ = np.zeros((round(h_mm / RES_MM), round(w_mm / RES_MM)), dtype=bool)
        self.box(0, 0, w_mm, 100)
        self.box(0, h_mm - 100, w_mm, h_mm)
        self.box(0, 0, 100, h_mm)
        self.box(w_mm - 100, 0, w_mm, h_mm)

    def box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Fill [x0, x1] × [y0, y1] mm (y up)."""
        i0, i1 = round(y0 / RES_MM), round(y1 / RES_MM)
        j0, j1 = round(x0 / RES_MM), round(x1 / RES_MM)
        self.occ[i0:i1, j0:j1] = True

    def clear(self, x0: float, y0: float, x1: float, y1: float) -> None:
        i0, i1 = round(y0 / RES_MM), round(y1 / RES_MM)
        j0, j1 = round(x0 / RES_MM), round(x1 / RES_MM)
        self.occ[i0:i1, j0:j1] = False

    def save(self, name: str) -> None:
        img = np.where(self.occ[::-1], 0, 254).astype(np.uint8)  # row 0 = top
        h, w = img.shape
        (HERE / f"{name}.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
        (HERE / f"{name}.yaml").write_text(
            f"image: {name}.pgm\nresolution: {RES_MM / 1000:g}\norigin: [0.0, 0.0, 0.0]\n"
            "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")


def scenario(name: str, map_name: str, start: tuple, goal: tuple, text: str) -> None:
    (HERE / f"{name}.scenario.yaml").write_text(
        f"# {text}\nname: {name}\nmap: {map_name}.yaml\ndescription: \"{text}\"\n"
        f"start: {{x_mm: {start[0]:g}, y_mm: {start[1]:g}, theta_deg: {start[2]:g}}}\n"
        f"goal: {{x_mm: {goal[0]:g}, y_mm: {goal[1]:g}}}\n")


def rooms() -> None:
    """Three rooms off a hall, 800 mm doorways, furniture in the rooms."""
    c = Canvas(12000, 8000)
    c.box(4000, 100, 4100, 7900)       # wall between room A and the hall
    c.clear(4000, 5600, 4100, 6400)    # 800 mm doorway A → hall
    c.box(8000, 100, 8100, 7900)       # wall between hall and rooms B/C
    c.clear(8000, 1200, 8100, 2000)    # 800 mm doorway hall → room C
    c.box(8100, 4000, 11900, 4100)     # wall between rooms B and C
    c.clear(10400, 4000, 11200, 4100)  # 800 mm doorway C → B
    c.box(1200, 1500, 2600, 2600)      # table in room A
    c.box(600, 4200, 1600, 4800)       # cupboard in room A
    c.box(5600, 2200, 6500, 4800)      # pillar block in the hall
    c.box(9000, 2600, 9800, 3300)      # crate in room C
    c.box(9200, 5400, 10400, 6400)     # table in room B
    c.save("rooms")
    scenario("rooms", "rooms", (2000, 800, 90), (10000, 7000),
             "three rooms and a hall, 800 mm doorways, furniture; "
             "goal 12 body lengths away")


def corridor() -> None:
    """A winding 800 mm corridor; its four right-angle corners are 1100 mm square junctions."""
    c = Canvas(10000, 6000)
    c.box(100, 100, 9900, 5900)
    # carve the corridor: left leg up, top leg right, down, right, up to the exit room
    c.clear(300, 300, 1100, 5000)        # leg 1 (x 300..1100), up
    c.clear(300, 4200, 5000, 5000)       # leg 2 (y 4200..5000), right
    c.clear(4200, 1000, 5000, 5000)      # leg 3 (x 4200..5000), down
    c.clear(4200, 1000, 8200, 1800)      # leg 4 (y 1000..1800), right
    c.clear(7400, 1000, 8200, 4000)      # leg 5 (x 7400..8200), up
    c.clear(6800, 3800, 9700, 5700)      # exit room
    # corners: 1100 mm square junctions — the body (800 mm) turns in place there only at a
    # few spots; the legs themselves stay 800 mm wide
    c.clear(300, 3900, 1400, 5000)
    c.clear(3900, 3900, 5000, 5000)
    c.clear(4200, 1000, 5300, 2100)
    c.clear(7100, 1000, 8200, 2100)
    c.save("corridor")
    scenario("corridor", "corridor", (700, 1000, 90), (8800, 4900),
             "winding 800 mm corridor, four right-angle corners in 1100 mm junctions, "
             "into a small room")


def clutter() -> None:
    """An open hall with boxes on a jittered grid; gaps of at least 800 mm."""
    c = Canvas(14000, 9000)
    rng = np.random.default_rng(5)
    for gx in range(4):
        for gy in range(3):
            x = 2200 + gx * 2900 + rng.uniform(-300, 300)
            y = 1700 + gy * 2700 + rng.uniform(-300, 300)
            w, h = rng.uniform(900, 1700), rng.uniform(900, 1500)
            c.box(x - w / 2, y - h / 2, x + w / 2, y + h / 2)
    c.box(6000, 100, 6100, 9000)  # a partition, wall to wall, with one 800 mm gap
    c.clear(6000, 7000, 6100, 7800)
    c.save("clutter")
    scenario("clutter", "clutter", (800, 800, 0), (13000, 8000),
             "cluttered hall with boxes and a partition with an 800 mm gap; goal 20 body "
             "lengths away")


def alcove() -> None:
    """A dead-end alcove 1000 mm wide and 1500 mm deep at the end of an 800 mm corridor from
    a room; the robot has crawled in (its body wholly inside, facing the dead end, 400 mm
    short of it) and must turn round in the alcove and crawl back to the room.

    Neither the corridor (800 mm) nor the alcove's mouth is wide enough to turn round in
    (the straight body turning in place needs about 950 mm: L plus the collision test's
    margins); the alcove's free circle, about 465 mm by the planner's conservative test,
    holds the swept circle of Turn-in-Place (407 mm) and of CMU's turn-in-place (393 mm),
    not that of frequency turning (491 mm), the Omega Turn (516 mm) or conical sidewinding
    (858 mm) (docs/turning.md)."""
    c = Canvas(7500, 3000)
    c.box(2900, 100, 4700, 2900)      # the block the corridor runs through
    c.clear(2900, 1100, 4700, 1900)   # the 800 mm corridor, room → alcove
    c.box(4700, 100, 7400, 1000)      # the alcove's side walls: 1000 mm wide (y 1000..2000)
    c.box(4700, 2000, 7400, 2900)
    c.box(6200, 100, 7400, 2900)      # the dead end: 1500 mm deep (x 4700..6200)
    c.save("alcove")
    scenario("alcove", "alcove", (5400, 1500, 0), (1200, 1500),
             "a dead-end alcove 1000 mm wide and 1500 mm deep off an 800 mm corridor: the "
             "robot, inside and facing the dead end, must turn round there and crawl back to "
             "the room")


def floor() -> None:
    """The fleet's floor: a lobby 5800 mm square between four columns, where three robots'
    routes cross (``scenarios/fleet.fleet.yaml``): one west to east, one south to north, one
    north-west to south-east, their crossings 400–500 mm apart in the middle."""
    c = Canvas(6000, 6000)
    for x, y in ((1500, 1500), (4500, 1500), (1500, 4500), (4500, 4500)):
        c.box(x - 300, y - 300, x + 300, y + 300)  # columns, 600 mm square
    c.save("floor")


if __name__ == "__main__":
    floor()
    rooms()
    corridor()
    clutter()
    alcove()
