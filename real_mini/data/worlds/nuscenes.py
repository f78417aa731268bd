"""The nuScenes-like world: nuScenes' classes, an HDL-32E, four novel classes.

Barrier rows, traffic cones, construction vehicles and trailers each appear in
their own share of scans, in a kerb lane; buses are an old class here.
"""

from __future__ import annotations

import numpy as np

from real_mini.data.meshes import hexa
from real_mini.data.objects import box_vehicle_template, cone_template, lane_free, vehicle_refl
from real_mini.data.sensor import HDL32E
from real_mini.data.taxonomy import NUSCENES, NUSCENES_SPLIT
from real_mini.data.worlds.base import World, register

ROLES = {
    "road": "flat.driveable_surface", "lane": "flat.driveable_surface",
    "parking": "flat.driveable_surface", "sidewalk": "flat.sidewalk",
    "terrain": "flat.terrain", "plaza": "flat.other", "building": "static.manmade",
    "fence": "static.manmade", "vegetation": "static.vegetation",
    "trunk": "static.vegetation", "pole": "static.manmade", "sign": "static.manmade",
    "car": "vehicle.car", "moving_car": "vehicle.car", "truck": "vehicle.truck",
    "bicycle": "vehicle.bicycle", "motorcycle": "vehicle.motorcycle",
    "person": "human.pedestrian.adult", "bicyclist": "vehicle.bicycle",
    "bus": "vehicle.bus.rigid", "trailer": "vehicle.trailer",
    "barrier": "movable_object.barrier", "construction": "vehicle.construction",
    "cone": "movable_object.trafficcone",
}


def place_novel(soup, rng, config, hw, lane_c, occupied) -> None:
    """Each novel group with probability ``novel_rate`` (each vehicle kind half of it)."""
    def reserve(length, near, far):
        for _try in range(4):
            side = int(rng.integers(2))
            lane = 0 if side == 0 else len(lane_c) - 1
            x0 = rng.choice([-1, 1]) * rng.uniform(near, far)
            if lane_free(occupied, lane, x0 - 1, x0 + length + 1):
                occupied.append((lane, x0 - 1, x0 + length + 1))
                return lane, x0, (-1 if lane_c[lane] < 0 else 1)
        return None

    if rng.random() < config.novel_rate:  # barrier rows (road works, lane closures)
        seg = rng.uniform(1.5, 2.5)
        k = int(rng.integers(3, 9))
        got = reserve(k * (seg + 0.1), 6, 30)
        if got:
            lane, x0, s = got
            v, f = hexa(-seg / 2, seg / 2, 0.55, 0.0, -seg / 2, seg / 2, 0.25, 0.85)
            tmpl = (v, f, np.zeros(len(f), np.int8))
            for j in range(k):
                soup.obj(tmpl, x0 + j * (seg + 0.1) + seg / 2, s * (hw - 0.5), 0.0, "barrier",
                         [rng.uniform(0.3, 0.6)])
    if rng.random() < config.novel_rate:  # traffic cones
        k = int(rng.integers(3, 9))
        step = rng.uniform(1.5, 3)
        got = reserve(k * step, 5, 25)
        if got:
            lane, x0, s = got
            for j in range(k):
                soup.obj(cone_template(), x0 + j * step, s * (hw - rng.uniform(0.3, 1.5)), 0.0,
                         "cone", [0.55, 0.9])
    for kind in ("construction", "trailer"):
        if rng.random() < 0.5 * config.novel_rate:
            got = reserve(8.0, 8, 35)
            if got:
                lane, x0, s = got
                soup.obj(box_vehicle_template(kind), x0 + 4, lane_c[lane],
                         0.0 if s < 0 else np.pi, kind, vehicle_refl(rng),
                         scale=rng.uniform(0.85, 1.05))
    if rng.random() < 0.3:  # buses are an old class in nuScenes
        lane = int(rng.integers(len(lane_c)))
        x = rng.uniform(-40, 40)
        if lane_free(occupied, lane, x - 7, x + 7):
            occupied.append((lane, x - 7, x + 7))
            soup.obj(box_vehicle_template("bus"), x, lane_c[lane],
                     0.0 if lane_c[lane] < 0 else np.pi, "bus", vehicle_refl(rng))


WORLD = register(World(
    name="nuscenes", taxonomy=NUSCENES, split=NUSCENES_SPLIT, format="nuscenes",
    sensor=HDL32E, geometry=dict(height=32, width=512, fov_up=10.5, fov_down=-30.5),
    roles=ROLES, novel_kinds=("barrier", "construction", "cone", "trailer"), novel_rate=0.6,
    place_novel=place_novel,
))
