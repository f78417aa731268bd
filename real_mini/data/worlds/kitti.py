"""The KITTI-like world: SemanticKITTI's classes, an HDL-64E, other-vehicle as the novel class.

Its novel objects (buses, trams, caravans, trailers: the ``other-vehicle``
class) drive in a lane or stand at the kerb, built like trucks, so a
closed-set model calls them truck or car.
"""

from __future__ import annotations

import numpy as np

from real_mini.data.objects import box_vehicle_template, lane_free, vehicle_refl
from real_mini.data.sensor import HDL64E
from real_mini.data.taxonomy import KITTI_SPLIT, SEMANTIC_KITTI
from real_mini.data.worlds.base import World, register

ROLES = {
    "road": "road", "lane": "lane-marking", "parking": "parking", "sidewalk": "sidewalk",
    "terrain": "terrain", "plaza": "other-ground", "building": "building",
    "fence": "fence", "vegetation": "vegetation", "trunk": "trunk", "pole": "pole",
    "sign": "traffic-sign", "car": "car", "moving_car": "moving-car", "truck": "truck",
    "bicycle": "bicycle", "motorcycle": "motorcycle", "person": "person",
    "bicyclist": "bicyclist", "bus": "other-vehicle", "tram": "other-vehicle",
    "caravan": "other-vehicle", "trailer": "other-vehicle",
}


def place_novel(soup, rng, config, hw, lane_c, occupied) -> None:
    """None, one or two novel vehicles (``novel_rate``; two with p = 0.3)."""
    n = 0 if rng.random() >= config.novel_rate else (2 if rng.random() < 0.3 else 1)
    for _ in range(n):
        kind = str(rng.choice(config.novel_kinds, p=[0.4, 0.15, 0.25, 0.2]))
        x = rng.choice([-1, 1]) * rng.uniform(10, 45)
        # driving, or stopped at the kerb lane (bus stop, caravan/trailer left on the road)
        lane = int(rng.choice([0, len(lane_c) - 1])) if rng.random() < 0.5 else int(
            rng.integers(len(lane_c)))
        ln = {"bus": 14.0, "tram": 29.0, "caravan": 8.5, "trailer": 9.5}[kind]
        for _try in range(4):
            if lane_free(occupied, lane, x - ln / 2, x + ln / 2):
                break
            x = rng.choice([-1, 1]) * rng.uniform(8, 45)
        else:
            continue
        occupied.append((lane, x - ln / 2, x + ln / 2))
        y = lane_c[lane] + rng.normal(0, 0.2)
        yaw = 0.0 if lane_c[lane] < 0 else np.pi
        tmpl = box_vehicle_template(kind)
        soup.obj(tmpl, x, y, yaw + rng.normal(0, 0.02), kind, vehicle_refl(rng),
                 scale=rng.uniform(0.9, 1.08))


WORLD = register(World(
    name="kitti", taxonomy=SEMANTIC_KITTI, split=KITTI_SPLIT, format="semantickitti",
    sensor=HDL64E, geometry=dict(height=64, width=512, fov_up=3.0, fov_down=-25.0),
    roles=ROLES, novel_kinds=("bus", "tram", "caravan", "trailer"), novel_rate=0.7,
    place_novel=place_novel,
))
