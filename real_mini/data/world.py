"""Procedural street worlds ray-cast by a spinning LiDAR.

A scene is a straight street (optionally with a crossing) whose sides hold
parking strips, curbs, sidewalks, terrain, buildings, fences and vegetation,
populated by parked and moving road users and by rare *novel* objects. The
novel objects reuse the construction of old ones (box body + wheels), so a
closed-set model confuses them with trucks or cars: the open-set failure the
REAL paper addresses (Sec. 1, Fig. 1) is real, not staged.

This module lays out the street (:func:`generate_scan`); the meshes and the
triangle soup are in :mod:`real_mini.data.meshes`, the object templates in
:mod:`real_mini.data.objects`, and what differs between worlds (classes,
sensor, novel objects) in the registry :mod:`real_mini.data.worlds`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real_mini.data.meshes import Soup, box, cyl
from real_mini.data.objects import (
    box_vehicle_template,
    lane_free,
    person_template,
    place_building,
    place_bush,
    place_car,
    place_hedge,
    place_terrain,
    place_tree,
    twowheeler_template,
    vehicle_refl,
)
from real_mini.data.scan import Scan
from real_mini.data.sensor import SensorConfig, simulate
from real_mini.data.taxonomy import Taxonomy
from real_mini.data.worlds import WORLDS, get_world

__all__ = ["WORLDS", "WorldConfig", "generate_scan", "world_config"]


@dataclass(frozen=True)
class WorldConfig:
    """Which world, which sensor, and the densities of the scene generator."""

    world: str
    sensor: SensorConfig
    taxonomy: str
    novel_kinds: tuple[str, ...]  # roles of the novel objects of this world
    # kitti: probability that a scan holds novel objects (1, or 2 with p=0.3);
    # nuscenes: probability of each novel group (barriers, cones; half of it per vehicle kind)
    novel_rate: float = 0.7
    crossing_prob: float = 0.35
    parked_prob: float = 0.2  # occupancy of a parking slot
    moving_cars: float = 1.5  # mean moving cars per scan
    street_length: float = 85.0  # half length of the street (m); little is seen beyond

    @property
    def taxonomy_obj(self) -> Taxonomy:
        return get_world(self.world).taxonomy


def world_config(world: str) -> WorldConfig:
    """Default config of a registered world (``kitti``: HDL-64E, ``nuscenes``: HDL-32E)."""
    w = get_world(world)
    return WorldConfig(world=w.name, sensor=w.sensor, taxonomy=w.taxonomy.name,
                       novel_kinds=w.novel_kinds, novel_rate=w.novel_rate)


# ---------------------------------------------------------------- scene layout


@dataclass
class _Side:
    s: int
    park_w: float
    park_role: str
    curb_h: float
    walk_w: float
    green_w: float
    setback: float
    density: float  # probability that a block slot holds a building
    max_h: float
    plaza: bool


def _side_params(rng, style):
    if style == "urban":
        green, dens, max_h = rng.choice([0.0, 0.0, 1.5, 3.0]), rng.uniform(0.6, 0.9), 22.0
    elif style == "suburban":
        green, dens, max_h = rng.uniform(2.0, 12.0), rng.uniform(0.3, 0.65), 10.0
    else:
        green, dens, max_h = rng.uniform(5.0, 25.0), rng.uniform(0.0, 0.2), 8.0
    return dict(
        park_w=float(rng.choice([0.0, 2.2, 2.4])) if style != "rural" else 0.0,
        park_role="parking" if rng.random() < 0.4 else "road",  # cars parked on the road edge
        curb_h=rng.uniform(0.1, 0.18), walk_w=rng.uniform(1.5, 4.5) if style != "rural"
        else rng.choice([0.0, 1.5]), green_w=float(green),
        setback=rng.uniform(0.0, 4.0) if style == "urban" else rng.uniform(2.0, 10.0),
        density=dens, max_h=max_h, plaza=rng.random() < 0.02,
    )


def _street(soup, rng, cfg, hw, sides, intervals, road_range, lanes, style, is_main):
    """Road, lane markings and both sides of a street along local x."""
    xa, xb = road_range
    soup.quad(xa, xb, -hw, hw, 0.0, "road", rng.uniform(0.36, 0.46))
    # lane markings: centre dashes and edge lines, bright paint just above the asphalt
    if rng.random() < 0.75:
        dash = np.arange(xa, xb, 9.0)
        for yl in lanes[1:-1]:
            for x in dash:
                soup.quad(x, x + 3.0, yl - 0.07, yl + 0.07, 0.004, "lane", 0.75)
        for s in (-1, 1):
            soup.quad(xa, xb, s * (hw - 0.35) - 0.06, s * (hw - 0.35) + 0.06, 0.004, "lane", 0.7)
    for sd in sides:
        s = sd.s
        for a, b in intervals:
            if b - a < 1.0:
                continue
            e0 = hw
            if sd.park_w > 0:
                refl = rng.uniform(0.3, 0.4)
                soup.quad(a, b, s * e0, s * (e0 + sd.park_w), 0.0, sd.park_role, refl)
                e0 += sd.park_w
            e1 = e0 + sd.walk_w
            hc = sd.curb_h
            if sd.walk_w > 0:
                curb = np.array([[a, s * e0, 0], [b, s * e0, 0], [b, s * e0, hc], [a, s * e0, hc]])
                soup.add(curb,
                         np.array([[0, 1, 2], [0, 2, 3]]), "sidewalk", 0.4)
                soup.quad(a, b, s * e0, s * e1, hc, "sidewalk", rng.uniform(0.42, 0.52))
            else:
                hc = 0.0
            e2 = e1 + sd.green_w
            if sd.green_w > 0:
                role = "plaza" if sd.plaza else "terrain"
                y0, y1 = sorted((s * e1, s * e2))
                place_terrain(soup, rng, a, b, y0, y1, hc - 0.03, role=role,
                         rough=0.02 if sd.plaza else 0.05)
            # background terrain behind everything, visible through gaps between buildings
            y0, y1 = sorted((s * e2, s * (e2 + 35.0)))
            place_terrain(soup, rng, a, b, y0, y1, hc - 0.05, cell=4.0, rough=0.08)
            yf = e2 + sd.setback
            x = a + rng.uniform(-5, 5)
            while x < b:
                if rng.random() < sd.density:
                    ln = rng.uniform(8, 35)
                    x1 = min(x + ln, b)
                    if x1 - x > 3:
                        place_building(soup, rng, max(x, a), x1, yf + rng.uniform(-0.5, 0.8), s,
                                  rng.uniform(3.5, sd.max_h), rng.uniform(8, 15), hc - 0.05)
                    x = x1 + rng.uniform(0, 1.0)
                else:
                    ln = rng.uniform(4, 20)
                    x1 = min(x + ln, b)
                    xl = max(x, a)
                    u = rng.random()
                    if u < 0.4 and x1 - xl > 1:
                        hf = rng.uniform(0.8, 2.2)
                        v, f = box((xl + x1) / 2, s * (yf + rng.uniform(-1, 1)), hc + hf / 2,
                                    x1 - xl, 0.06, hf)
                        soup.add(v, f, "fence", rng.uniform(0.15, 0.4))
                    elif u < 0.75 and x1 - xl > 2:
                        place_hedge(soup, rng, xl, x1, s * (yf + 0.5), hc, rng.uniform(0.8, 1.6))
                    trees = rng.poisson(2.5 if style != "urban" else 1.2)
                    # a gap that ends before the street does: nothing of it to plant
                    for _ in range(trees if x1 >= xl else 0):
                        place_tree(soup, rng, rng.uniform(xl, x1),
                                   s * (yf + rng.uniform(2, 15)), hc)
                    x = x1
            # street trees, bushes, lamps and signs along this side
            if rng.random() < (0.85 if style != "urban" else 0.55):
                spacing = rng.uniform(8, 16)
                yt = e1 + min(sd.green_w / 2, 1.5) if sd.green_w > 0 else e1 - 0.8
                for x in np.arange(a + rng.uniform(0, spacing), b, spacing):
                    if rng.random() < 0.85:
                        place_tree(soup, rng, x + rng.normal(0, 0.5), s * yt, hc)
            if sd.green_w > 1.5 and rng.random() < 0.4:
                # hedge rows and shrubs right behind the sidewalk (very common in KITTI)
                xh = a
                while xh < b - 2:
                    lh = rng.uniform(4, 25)
                    if rng.random() < 0.6:
                        place_hedge(soup, rng, xh, min(xh + lh, b), s * (e1 + 0.8), hc,
                               rng.uniform(0.7, 1.4))
                    xh += lh + rng.uniform(1, 8)
            if sd.green_w > 1.5:
                for _ in range(rng.poisson(0.1 * (b - a))):
                    place_bush(soup, rng, rng.uniform(a, b),
                               s * rng.uniform(e1 + 0.5, e2 - 0.3), hc, rng.uniform(0.4, 1.4))
            lamp_sp = rng.uniform(20, 40)
            for x in np.arange(a + rng.uniform(0, lamp_sp), b, lamp_sp):
                v, f = cyl(x, s * (e0 + 0.5), hc, rng.uniform(0.08, 0.15), rng.uniform(5, 9), n=8)
                soup.add(v, f, "pole", rng.uniform(0.05, 0.5))
            for _ in range(rng.poisson(0.025 * (b - a))):
                x = rng.uniform(a, b)
                hp = rng.uniform(2.0, 3.2)
                v, f = cyl(x, s * (e0 + 0.35), hc, 0.04, hp, n=6)
                soup.add(v, f, "pole", 0.35)
                if rng.random() < 0.5:
                    v, f = box(x, s * (e0 + 0.35), hc + hp + 0.3, 0.05, 0.7, 0.6)
                else:
                    v, f = cyl(x - 0.03, s * (e0 + 0.35), hc + hp + 0.3, 0.35, 0.05, n=10,
                                axis="x")
                soup.add(v, f, "sign", rng.uniform(0.75, 0.98))
            # pedestrians, parked bikes and motorcycles
            for _ in range(rng.poisson(0.012 * (b - a))):
                yp = s * rng.uniform(e0 + 0.4, max(e1, e0 + 1.5))
                soup.obj(person_template(), rng.uniform(a, b), yp,
                         rng.uniform(0, 2 * np.pi), "person", [rng.uniform(0.15, 0.45)],
                         scale=rng.uniform(0.88, 1.08), z=hc)
            for _ in range(rng.poisson(0.006 * (b - a))):
                soup.obj(twowheeler_template("bicycle"), rng.uniform(a, b), s * (e1 - 0.4),
                         np.pi / 2 + rng.normal(0, 0.2), "bicycle", [0.3, 0.1, 0.08, 0.8, 0.3],
                         z=hc)
            # parked vehicles along the curb (parking strip, or the road edge)
            yc = hw + sd.park_w / 2
            if sd.park_w > 0:
                x = a + rng.uniform(0, 3)
                while x < b - 4:
                    u = rng.random()
                    yaw = (0.0 if s < 0 else np.pi) + rng.normal(0, 0.03)
                    if u < cfg.parked_prob:
                        ln = place_car(soup, rng, x + 2.6, s * (yc + rng.normal(0, 0.1)), yaw,
                                       "car")
                        x += ln + rng.uniform(0.6, 2.0)
                    elif u < cfg.parked_prob + 0.04:
                        soup.obj(twowheeler_template("motorcycle"), x + 1, s * yc, yaw,
                                 "motorcycle", vehicle_refl(rng))
                        x += 2.5
                    elif u < cfg.parked_prob + 0.055:
                        soup.obj(box_vehicle_template("truck"), x + 4, s * (yc - 0.2), yaw,
                                 "truck", vehicle_refl(rng), scale=rng.uniform(0.85, 1.1))
                        x += 9
                    else:
                        x += rng.uniform(2, 8)


def _street_road_only(soup, rng, hw, xr):
    # the crossing's other half; the junction itself belongs to the main road
    soup.quad(xr[0], xr[1], -hw, hw, 0.0, "road", rng.uniform(0.36, 0.46))


def generate_scan(config: WorldConfig, seed: int) -> Scan:
    """Build a random street scene from ``seed`` and ray-cast it with ``config.sensor``."""
    return _generate(config, seed)[0]


def _generate(config: WorldConfig, seed: int):
    rng = np.random.default_rng(seed)
    tax = config.taxonomy_obj
    roles = {r: tax.raw_id(n) for r, n in get_world(config.world).roles.items()}
    soup = Soup(roles)
    L = config.street_length

    style = rng.choice(["urban", "suburban", "rural"], p=[0.25, 0.45, 0.3])
    n_lanes = int(rng.choice([2, 2, 2, 3, 4]))
    lane_w = rng.uniform(2.75, 3.5)
    hw = n_lanes * lane_w / 2
    lanes = [-hw + k * lane_w for k in range(n_lanes + 1)]
    lane_c = [-hw + (k + 0.5) * lane_w for k in range(n_lanes)]
    sides = [_Side(s=s, **_side_params(rng, style)) for s in (-1, 1)]

    # base ground under everything, so no downward ray escapes through a seam
    soup.quad(-200, 200, -200, 200, -0.12, "terrain", 0.3)

    crossing = style != "rural" and rng.random() < config.crossing_prob
    main_iv = [(-L, L)]
    if crossing:
        xc = rng.uniform(-35, 35)
        hw2 = rng.uniform(3.0, 7.0)
        gap = hw2 + 3.0
        main_iv = [(-L, xc - gap), (xc + gap, L)]
    _street(soup, rng, config, hw, sides, main_iv, (-L, L), lanes, style, True)
    if crossing:
        m = soup.mark()
        sides2 = [_Side(s=s, **_side_params(rng, style)) for s in (-1, 1)]
        for sd in sides2:
            sd.walk_w = max(sd.walk_w, 1.5)
        edge = hw + max(sd.park_w + sd.walk_w for sd in sides)
        iv = [(-L, -edge), (edge, L)]
        lanes2 = [-hw2, 0.0, hw2]
        _street(soup, rng, config, hw2, sides2, iv, (hw, L), lanes2, style, False)
        _street_road_only(soup, rng, hw2, (-L, -hw))
        # sidewalk corners where the two streets meet (else the base terrain shows through)
        for sx in (-1, 1):
            for sy in (-1, 1):
                soup.quad(sx * hw, sx * (edge + 0.5), sy * hw2, sy * (gap + 0.5), 0.14,
                          "sidewalk", 0.38)
        rot = np.array([[0.0, -1.0], [1.0, 0.0]])
        soup.transform_since(m, rot, np.array([xc, 0.0]))

    ego_lane = int(rng.integers(n_lanes))
    # keep the ego lane free around the sensor, and neighbours out of arm's reach
    occupied = [(ego_lane, -7.0, 7.0)] + [(k, -4.0, 4.0) for k in range(n_lanes)]
    get_world(config.world).place_novel(soup, rng, config, hw, lane_c, occupied)
    n_moving = rng.poisson(config.moving_cars)
    for _ in range(n_moving + 12):
        if n_moving <= 0:
            break
        lane = int(rng.integers(n_lanes))
        x = rng.uniform(-60, 60)
        if lane_free(occupied, lane, x - 4, x + 4):
            occupied.append((lane, x - 4, x + 4))
            yaw = 0.0 if lane_c[lane] < 0 else np.pi  # right-hand traffic
            place_car(soup, rng, x, lane_c[lane] + rng.normal(0, 0.2), yaw + rng.normal(0, 0.02),
                 "moving_car")
            n_moving -= 1
    if rng.random() < 0.12:
        lane = int(rng.integers(n_lanes))
        x = rng.uniform(-50, 50)
        if lane_free(occupied, lane, x - 6, x + 6):
            occupied.append((lane, x - 6, x + 6))
            soup.obj(box_vehicle_template(str(rng.choice(["truck", "truck_long"]))), x,
                     lane_c[lane], rng.choice([0.0, np.pi]), "truck", vehicle_refl(rng))
    if rng.random() < 0.2:  # a cyclist at the kerb edge of an outer lane
        lane = int(rng.choice([0, n_lanes - 1]))
        x = rng.uniform(-35, 35)
        s = -1 if lane_c[lane] < 0 else 1
        if lane_free(occupied, lane, x - 1.5, x + 1.5):
            occupied.append((lane, x - 1.5, x + 1.5))
            soup.obj(twowheeler_template("bicyclist"), x, s * (hw - 0.7),
                     0.0 if s < 0 else np.pi, "bicyclist", [0.3, 0.1, 0.08, 0.8, 0.3],
                     scale=rng.uniform(0.92, 1.05))

    # sensor pose: in the ego lane, heading along the street with a little yaw
    ys = lane_c[ego_lane] + rng.normal(0, 0.3)
    yaw = rng.normal(0, np.radians(4))
    v, f, sem, inst, refl = soup.arrays()
    c, s = np.cos(yaw), np.sin(yaw)
    p = v - [0.0, ys, config.sensor.mount_height]
    local = np.c_[c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1], p[:, 2]]
    ret = simulate(config.sensor, local, f, refl, rng)
    pts = np.c_[ret.xyz, ret.remission].astype(np.float32)
    scan = Scan(points=pts, semantic=sem[ret.primitive], instance=inst[ret.primitive],
                ring=ret.ring, name=f"{config.world}-{seed:06d}")
    return scan, ret.cast_seconds, len(f)
