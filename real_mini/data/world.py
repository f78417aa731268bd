"""Procedural street worlds ray-cast by a spinning LiDAR.

A scene is a straight street (optionally with a crossing) whose sides hold
parking strips, curbs, sidewalks, terrain, buildings, fences and vegetation,
populated by parked and moving road users and by rare *novel* objects. The
novel objects reuse the construction of old ones (box body + wheels), so a
closed-set model confuses them with trucks or cars: the open-set failure the
REAL paper addresses (Sec. 1, Fig. 1) is real, not staged.

Meshes are numpy vertex/triangle arrays built once per template and cached; a
scene is transforms + one concatenation into a triangle soup with per-triangle
semantic id, instance id and reflectivity, ray-cast in one call by
:func:`real_mini.data.sensor.simulate`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.sensor import HDL32E, HDL64E, SensorConfig, simulate
from real_mini.data.taxonomy import NUSCENES, SEMANTIC_KITTI, Taxonomy
from real_mini.errors import ConfigError

WORLDS = ("kitti", "nuscenes")

# Scene roles -> raw class names of each world's taxonomy (ids come from taxonomy.raw_id).
_ROLE_NAMES: dict[str, dict[str, str]] = {
    "kitti": {
        "road": "road", "lane": "lane-marking", "parking": "parking", "sidewalk": "sidewalk",
        "terrain": "terrain", "plaza": "other-ground", "building": "building",
        "fence": "fence", "vegetation": "vegetation", "trunk": "trunk", "pole": "pole",
        "sign": "traffic-sign", "car": "car", "moving_car": "moving-car", "truck": "truck",
        "bicycle": "bicycle", "motorcycle": "motorcycle", "person": "person",
        "bicyclist": "bicyclist", "bus": "other-vehicle", "tram": "other-vehicle",
        "caravan": "other-vehicle", "trailer": "other-vehicle",
    },
    "nuscenes": {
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
    },
}
_THING_ROLES = frozenset({
    "car", "moving_car", "truck", "bicycle", "motorcycle", "person", "bicyclist", "bus",
    "tram", "caravan", "trailer", "barrier", "construction", "cone",
})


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
        return SEMANTIC_KITTI if self.taxonomy == "semantickitti" else NUSCENES


def world_config(world: str) -> WorldConfig:
    """Default config of a world: ``kitti`` (HDL-64E) or ``nuscenes`` (HDL-32E)."""
    if world == "kitti":
        return WorldConfig(world="kitti", sensor=HDL64E, taxonomy="semantickitti",
                           novel_kinds=("bus", "tram", "caravan", "trailer"), novel_rate=0.7)
    if world == "nuscenes":
        return WorldConfig(world="nuscenes", sensor=HDL32E, taxonomy="nuscenes",
                           novel_kinds=("barrier", "construction", "cone", "trailer"),
                           novel_rate=0.6)
    raise ConfigError(f"unknown world {world!r}; use one of {', '.join(WORLDS)}")


# ---------------------------------------------------------------- mesh primitives

_BOX_F = np.array([
    [0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7],
    [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
], dtype=np.int64)


def _hexa(x0, x1, w0, z0, x2, x3, w1, z1, yc=0.0):
    """8-vertex hexahedron: bottom rectangle x0..x1 (width w0) at z0, top x2..x3 (w1) at z1."""
    v = np.array([
        [x0, yc - w0 / 2, z0], [x1, yc - w0 / 2, z0], [x1, yc + w0 / 2, z0], [x0, yc + w0 / 2, z0],
        [x2, yc - w1 / 2, z1], [x3, yc - w1 / 2, z1], [x3, yc + w1 / 2, z1], [x2, yc + w1 / 2, z1],
    ])
    return v, _BOX_F


def _box(cx, cy, cz, sx, sy, sz):
    v, f = _hexa(-sx / 2, sx / 2, sy, -sz / 2, -sx / 2, sx / 2, sy, sz / 2)
    return v + [cx, cy, cz], f


@cache
def _cyl_unit(n: int, caps: bool = True):
    a = np.arange(n) * 2 * np.pi / n
    ring = np.stack([np.cos(a), np.sin(a)], 1)
    v = np.concatenate([np.c_[ring, np.zeros(n)], np.c_[ring, np.ones(n)]])
    i = np.arange(n)
    j = (i + 1) % n
    f = [np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)]
    if caps:
        v = np.concatenate([v, [[0, 0, 0], [0, 0, 1]]])
        f += [np.stack([np.full(n, 2 * n), j, i], 1),
              np.stack([np.full(n, 2 * n + 1), i + n, j + n], 1)]
    return v, np.concatenate(f)


def _cyl(cx, cy, cz, r, h, n=10, axis="z", r_top=None):
    """Cylinder (or cone frustum) of radius r and length h starting at (cx,cy,cz) along axis."""
    v, f = _cyl_unit(n)
    v = v.copy()
    if r_top is None:
        v[:, :2] *= r
    else:
        v[:, :2] *= (r + (r_top - r) * v[:, 2:3])
    v[:, 2] *= h
    if axis == "y":  # wheels: axis along y, centred
        v = v[:, [0, 2, 1]] - [0, h / 2, 0]
    elif axis == "x":
        v = v[:, [2, 1, 0]]
    return v + [cx, cy, cz], f


@cache
def _ico(sub: int):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=sub)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def _merge(parts):
    """Merge [(v, f, tag)] into one template (V, F, tag per triangle)."""
    vs, fs, tags, n = [], [], [], 0
    for v, f, tag in parts:
        vs.append(np.asarray(v, dtype=np.float64))
        fs.append(f + n)
        tags.append(np.full(len(f), tag, dtype=np.int8))
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(tags)


# Tags of template triangles: what material they are and which role-part they belong to.
T_BODY, T_GLASS, T_WHEEL, T_LIGHT, T_SECOND = 0, 1, 2, 3, 4


def _wheels(xs, half_w, r, width, n=10):
    out = []
    for x in xs:
        for s in (-1, 1):
            v, f = _cyl(x, s * (half_w - width / 2), r, r, width, n=n, axis="y")
            out.append((v, f, T_WHEEL))
    return out


@cache
def _car_template(kind: str):
    """Cars: lower body + tapered glass cabin + 4 wheels (length along x, front at +x)."""
    L, W, H, clear, wr = {
        "compact": (3.8, 1.70, 1.45, 0.18, 0.29), "sedan": (4.6, 1.80, 1.45, 0.18, 0.31),
        "suv": (4.7, 1.90, 1.75, 0.25, 0.36), "van": (5.1, 1.95, 2.05, 0.22, 0.33),
        "pickup": (5.3, 1.95, 1.80, 0.28, 0.38),
    }[kind]
    belt = clear + 0.50 * (H - clear) if kind != "van" else clear + 0.45 * (H - clear)
    parts = [(*_hexa(-L / 2, L / 2, W, clear, -L / 2 + 0.05, L / 2 - 0.1, W * 0.98, belt), T_BODY)]
    if kind == "van":
        parts.append((*_hexa(-L / 2, L / 2 - 0.9, W * 0.98, belt, -L / 2, L / 2 - 1.6, W * 0.92, H),
                      T_GLASS))
    elif kind == "pickup":
        parts.append((*_hexa(-0.2, 1.4, W * 0.96, belt, 0.0, 1.0, W * 0.85, H), T_GLASS))
        parts.append((*_box(-1.6, 0, belt + 0.15, 2.0, W, 0.3), T_BODY))
    else:
        back = -L / 2 + (0.55 if kind == "suv" else 0.9)
        front = L / 2 - (1.3 if kind == "suv" else 1.5)
        tb = back + (0.15 if kind == "suv" else 0.45)
        parts.append((*_hexa(back, front, W * 0.96, belt, tb, front - 0.8, W * 0.8, H), T_GLASS))
    parts.append((*_box(L / 2 - 0.02, 0, belt - 0.12, 0.04, W * 0.8, 0.12), T_LIGHT))
    parts += _wheels((-L / 2 + 0.8, L / 2 - 0.85), W / 2 + 0.02, wr, 0.22)
    return _merge(parts)


@cache
def _box_vehicle_template(kind: str):
    """Trucks and the box-bodied novel vehicles share one construction (cab/body + wheels)."""
    parts = []
    if kind in ("truck", "truck_long"):
        L = 7.5 if kind == "truck" else 10.0
        W, H = 2.45, 3.4
        parts.append((*_hexa(L / 2 - 2.2, L / 2, W, 0.6, L / 2 - 2.2, L / 2 - 0.3, W * 0.95, 2.9),
                      T_BODY))
        parts.append((*_box(L / 2 - 0.3, 0, 2.2, 0.5, W * 0.9, 1.0), T_GLASS))
        parts.append((*_box(-0.25 - 1.1 + 0.05, 0, 0.6 + (H - 0.6) / 2 + 0.3, L - 2.5, W, H - 0.6),
                      T_BODY))
        parts += _wheels((L / 2 - 1.3, -L / 2 + 2.4, -L / 2 + 1.3), W / 2, 0.5, 0.35)
    elif kind == "bus":
        L, W, H = 12.0, 2.55, 3.1
        parts.append((*_hexa(-L / 2, L / 2, W, 0.35, -L / 2, L / 2 - 0.15, W, H), T_BODY))
        parts.append((*_box(0.2, 0, 2.0, L - 1.4, W + 0.02, 1.1), T_GLASS))
        parts.append((*_box(L / 2 - 0.05, 0, 2.0, 0.12, W * 0.9, 1.6), T_GLASS))
        parts += _wheels((L / 2 - 2.6, -L / 2 + 3.0), W / 2 + 0.02, 0.5, 0.3)
    elif kind == "tram":
        L, W, H = 27.0, 2.65, 3.4
        for x0 in (-L / 2, -L / 6, L / 6):  # three articulated sections
            parts.append((*_hexa(x0 + 0.2, x0 + L / 3 - 0.2, W, 0.45, x0 + 0.2, x0 + L / 3 - 0.2,
                                 W * 0.95, H), T_BODY))
            parts.append((*_box(x0 + L / 6, 0, 2.2, L / 3 - 1.4, W + 0.02, 1.2), T_GLASS))
            parts += _wheels((x0 + 1.6, x0 + L / 3 - 1.6), W / 2 - 0.1, 0.38, 0.2)
        parts.append((*_box(L / 2 - 0.6, 0, H + 0.3, 2.0, 0.6, 0.6), T_BODY))  # pantograph base
    elif kind == "caravan":
        L, W, H = 6.0, 2.3, 2.65
        parts.append((*_hexa(-L / 2, L / 2, W, 0.45, -L / 2 + 0.1, L / 2 - 0.5, W * 0.98, H),
                      T_BODY))
        parts.append((*_box(-0.5, 0, 1.7, 1.0, W + 0.02, 0.6), T_GLASS))
        parts.append((*_box(L / 2 + 0.6, 0, 0.45, 1.2, 0.12, 0.12), T_BODY))  # drawbar
        parts += _wheels((0.0,), W / 2 + 0.02, 0.34, 0.22)
    elif kind == "trailer":
        L, W, H = 7.0, 2.45, 3.3
        parts.append((*_box(0, 0, 0.95 + (H - 0.95) / 2, L, W, H - 0.95), T_BODY))
        parts.append((*_box(L / 2 + 0.7, 0, 0.9, 1.4, 0.15, 0.15), T_BODY))
        parts += _wheels((-L / 2 + 1.0, -L / 2 + 2.1), W / 2, 0.48, 0.32)
    elif kind == "construction":
        L, W, H = 7.0, 2.5, 3.0
        parts.append((*_hexa(L / 2 - 2.2, L / 2, W, 0.7, L / 2 - 2.2, L / 2 - 0.3, W * 0.95, 3.0),
                      T_BODY))
        parts.append((*_box(-1.1, 0, 1.1, L - 2.3, W, 0.9), T_BODY))  # chassis/tipper base
        parts.append((*_hexa(-L / 2, L / 2 - 2.4, W * 0.6, 1.5, -L / 2 + 0.5, 0.0, W * 0.5, 2.3),
                      T_SECOND))  # hopper / slewing body
        boom = _box(0, 0, 0, 6.0, 0.45, 0.45)
        c, s = np.cos(np.radians(35)), np.sin(np.radians(35))
        bv = boom[0] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) + [-1.0, 0, 3.6]
        parts.append((bv, boom[1], T_SECOND))  # crane arm
        parts.append((*_hexa(1.0, 2.2, 1.8, 5.0, 0.8, 2.6, 1.8, 6.0), T_SECOND))  # bucket
        parts += _wheels((L / 2 - 1.2, -L / 2 + 1.2, -L / 2 + 2.3), W / 2 + 0.05, 0.6, 0.45)
    else:  # pragma: no cover - programming error
        raise KeyError(kind)
    return _merge(parts)


@cache
def _person_template(pose: str = "walk"):
    """Legs, torso, arms and head; height 1.75 m before scaling."""
    parts = [
        (*_box(0.05, -0.11, 0.43, 0.16, 0.15, 0.86), T_BODY),
        (*_box(-0.06, 0.11, 0.43, 0.16, 0.15, 0.86), T_BODY),
        (*_box(0, 0, 1.17, 0.26, 0.44, 0.62), T_BODY),
        (*_box(0.03, -0.28, 1.12, 0.12, 0.1, 0.6), T_BODY),
        (*_box(-0.03, 0.28, 1.12, 0.12, 0.1, 0.6), T_BODY),
    ]
    hv, hf = _ico(0)
    parts.append((hv * [0.11, 0.1, 0.13] + [0, 0, 1.62], hf, T_BODY))
    if pose == "ride":
        v, f, t = _merge(parts)
        # lean forward and sit on the saddle (z offset), legs stay roughly vertical
        c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
        v = v @ np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]).T
        return v + [0.0, 0, 0.25], f, t
    return _merge(parts)


@cache
def _twowheeler_template(kind: str):
    """Bicycle, motorcycle and bicyclist (rider + bicycle share one label in SemanticKITTI)."""
    parts = []
    if kind in ("bicycle", "bicyclist"):
        for x in (-0.52, 0.52):
            v, f = _cyl(x, 0, 0.34, 0.34, 0.04, n=12, axis="y")
            parts.append((v, f, T_WHEEL))
        parts += [
            (*_box(0.0, 0, 0.55, 0.9, 0.04, 0.05), T_BODY),
            (*_box(-0.15, 0, 0.7, 0.05, 0.04, 0.45), T_BODY),
            (*_box(0.45, 0, 0.8, 0.05, 0.04, 0.5), T_BODY),
            (*_box(0.45, 0, 1.05, 0.06, 0.55, 0.04), T_BODY),
            (*_box(-0.18, 0, 0.93, 0.25, 0.12, 0.05), T_BODY),
        ]
        if kind == "bicyclist":
            pv, pf, pt = _person_template("ride")
            parts.append((pv * 0.95 + [-0.1, 0, 0.0], pf, T_BODY))
    else:
        for x in (-0.7, 0.7):
            v, f = _cyl(x, 0, 0.31, 0.31, 0.12, n=12, axis="y")
            parts.append((v, f, T_WHEEL))
        parts += [
            (*_hexa(-0.6, 0.5, 0.35, 0.35, -0.5, 0.4, 0.3, 0.8), T_BODY),
            (*_box(-0.35, 0, 0.88, 0.7, 0.28, 0.12), T_GLASS),
            (*_box(0.6, 0, 1.0, 0.08, 0.7, 0.05), T_BODY),
        ]
    return _merge(parts)


@cache
def _canopy_variants():
    """Leaf canopies: a jittered outer shell with holes over a smaller inner shell.

    Laser beams pass through gaps of real foliage; the holes give that depth scatter.
    """
    rng = np.random.default_rng(1234)
    out = []
    # low-poly on purpose: canopies dominate the triangle count and thus the cast time
    v1, f1 = _ico(1)
    v0, f0 = _ico(0)
    for _ in range(8):
        vo = v1 * rng.uniform(0.8, 1.2, (len(v1), 1))
        keep = rng.random(len(f1)) > 0.3
        vi = v0 * rng.uniform(0.55, 0.8, (len(v0), 1))
        out.append(_merge([(vo, f1[keep], T_BODY), (vi, f0, T_BODY)]))
    return out


@cache
def _bush_variants():
    rng = np.random.default_rng(99)
    v1, f1 = _ico(1)
    return [_merge([(v1 * rng.uniform(0.75, 1.2, (len(v1), 1)), f1, T_BODY)]) for _ in range(6)]


@cache
def _grid_faces(nx: int, ny: int):
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


# ---------------------------------------------------------------- triangle soup


class _Soup:
    """Accumulates meshes with per-triangle role, instance and reflectivity."""

    def __init__(self, roles: dict[str, int]):
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.sem: list[int] = []
        self.inst: list[int] = []
        self.refl: list[np.ndarray] = []
        self.counts: list[int] = []
        self.n = 0
        self.roles = roles
        self.next_instance = 1

    def mark(self) -> int:
        return len(self.v)

    def transform_since(self, mark: int, rot2: np.ndarray, t: np.ndarray) -> None:
        for k in range(mark, len(self.v)):
            v = self.v[k].copy()
            v[:, :2] = v[:, :2] @ rot2.T + t
            self.v[k] = v

    def add(self, v, f, role: str, refl, inst: int = 0) -> None:
        m = len(f)
        self.v.append(v)
        self.f.append(f + self.n)
        self.n += len(v)
        self.sem.append(self.roles[role])
        self.inst.append(inst)
        self.counts.append(m)
        self.refl.append(refl if np.ndim(refl) else np.full(m, refl, dtype=np.float32))

    def quad(self, x0, x1, y0, y1, z, role, refl) -> None:
        v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
        self.add(v, np.array([[0, 1, 2], [0, 2, 3]]), role, refl)

    def obj(self, tmpl, x, y, yaw, role, refl_by_tag, scale=1.0, z=0.0, inst=None) -> int:
        """Place a template; things get a fresh instance id."""
        v, f, tags = tmpl
        c, s = np.cos(yaw), np.sin(yaw)
        vv = np.empty_like(v)
        vv[:, 0] = (c * scale) * v[:, 0] - (s * scale) * v[:, 1] + x
        vv[:, 1] = (s * scale) * v[:, 0] + (c * scale) * v[:, 1] + y
        vv[:, 2] = scale * v[:, 2] + z
        if inst is None:
            inst = 0
            if role in _THING_ROLES:
                inst = self.next_instance
                self.next_instance += 1
        self.add(vv, f, role, np.asarray(refl_by_tag, dtype=np.float32)[tags], inst)
        return inst

    def arrays(self):
        counts = np.asarray(self.counts)
        sem = np.repeat(np.asarray(self.sem, dtype=np.uint32), counts)
        inst = np.repeat(np.asarray(self.inst, dtype=np.uint32), counts)
        return (np.concatenate(self.v), np.concatenate(self.f), sem, inst,
                np.concatenate(self.refl).astype(np.float32))


# ---------------------------------------------------------------- scene layout


def _vehicle_refl(rng, body=None):
    # tags: body (paint), glass, wheel, light/plate, second part
    # glossy paint reflects the beam away: most real car returns are dark (KITTI median ~0)
    paint = rng.choice([0.02, 0.05, 0.1, 0.2, 0.35, 0.5], p=[0.3, 0.25, 0.15, 0.12, 0.1, 0.08])
    body = paint if body is None else body
    return [body, 0.03, 0.04, 0.9, 0.3]


_CAR_KINDS = ("compact", "sedan", "suv", "van", "pickup")
_CAR_P = (0.25, 0.35, 0.2, 0.13, 0.07)
_CAR_LEN = {"compact": 3.8, "sedan": 4.6, "suv": 4.7, "van": 5.1, "pickup": 5.3}


def _car(soup, rng, x, y, yaw, role):
    kind = _CAR_KINDS[rng.choice(len(_CAR_KINDS), p=_CAR_P)]
    soup.obj(_car_template(kind), x, y, yaw, role, _vehicle_refl(rng),
             scale=rng.uniform(0.95, 1.05))
    return _CAR_LEN[kind]


def _tree(soup, rng, x, y, z, small=False):
    h = rng.uniform(0.8, 2.8) if not small else rng.uniform(0.5, 1.2)
    rt = rng.uniform(0.1, 0.28)
    v, f = _cyl(x, y, z, rt, h + 0.5, n=8)
    soup.add(v, f, "trunk", rng.uniform(0.3, 0.45))
    r = rng.uniform(1.8, 4.2) if not small else rng.uniform(0.9, 1.6)
    var = _canopy_variants()[rng.integers(8)]
    sc = np.array([r * rng.uniform(0.85, 1.15), r * rng.uniform(0.85, 1.15),
                   r * rng.uniform(0.75, 1.3)])
    soup.obj((var[0] * sc, var[1], var[2]), x, y, rng.uniform(0, 2 * np.pi), "vegetation",
             [rng.uniform(0.38, 0.55)], z=z + h + 0.8 * sc[2])


def _bush(soup, rng, x, y, z, r):
    var = _bush_variants()[rng.integers(6)]
    sc = np.array([r, r * rng.uniform(0.7, 1.3), r * rng.uniform(0.5, 0.9)])
    soup.obj((var[0] * sc, var[1], var[2]), x, y, rng.uniform(0, 2 * np.pi), "vegetation",
             [rng.uniform(0.35, 0.5)], z=z + 0.3 * sc[2])


def _hedge(soup, rng, x0, x1, y, z, width):
    n = max(2, int((x1 - x0) / 1.5) + 1)
    xs = np.linspace(x0, x1, n)
    h = rng.uniform(0.8, 2.0)
    # jittered 2-row strip of top vertices gives a bumpy hedge instead of a clean box
    top = h + rng.normal(0, 0.12, (n, 2))
    ys = np.array([y - width / 2, y + width / 2])
    vb = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    vtop = np.c_[vb, z + top.reshape(-1)]
    vbot = np.c_[vb, np.full(len(vb), z)]
    ft = _grid_faces(n, 2)
    i = np.arange(n - 1)
    a0, a1 = 2 * i, 2 * i + 2  # side y-
    b0, b1 = 2 * i + 1, 2 * i + 3  # side y+
    m = 2 * n
    side = np.concatenate([
        np.stack([a0, a1, a1 + m], 1), np.stack([a0, a1 + m, a0 + m], 1),
        np.stack([b0, b1, b1 + m], 1), np.stack([b0, b1 + m, b0 + m], 1),
    ])
    ends = np.array([[0, 1, 1 + m], [0, 1 + m, m], [m - 2, m - 1, 2 * m - 1],
                     [m - 2, 2 * m - 1, 2 * m - 2]])
    soup.add(np.concatenate([vtop, vbot]), np.concatenate([ft, side, ends]), "vegetation",
             rng.uniform(0.35, 0.5))


def _terrain(soup, rng, x0, x1, y0, y1, z, role="terrain", cell=2.0, rough=0.06):
    nx = max(2, int((x1 - x0) / cell) + 1)
    ny = max(2, int((y1 - y0) / cell) + 1)
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny), indexing="ij")
    gz = z + rng.normal(0, rough, gx.shape)
    v = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], 1)
    base = 0.5 if role == "terrain" else 0.4
    soup.add(v, _grid_faces(nx, ny), role, np.float32(base) + rng.uniform(-0.04, 0.06))


def _building(soup, rng, x0, x1, yf, s, height, depth, z):
    """Block with a facade at y = s*yf; storeys get slightly different setbacks."""
    refl = rng.uniform(0.3, 0.7)
    yc = s * (yf + depth / 2)
    v, f = _box((x0 + x1) / 2, yc, z + height / 2, x1 - x0, depth, height)
    soup.add(v, f, "building", refl)
    # facade details: ground-floor shop fronts, bays, balconies (reflectivity varies: glass)
    n = rng.integers(0, 4)
    for _ in range(n):
        w = rng.uniform(2, min(8.0, x1 - x0))
        xc = rng.uniform(x0 + w / 2, x1 - w / 2)
        zb = rng.uniform(0, max(0.1, height - 3))
        hh = rng.uniform(1.0, min(3.5, height - zb))
        dd = rng.uniform(0.3, 1.2)
        v, f = _box(xc, s * (yf - dd / 2), z + zb + hh / 2, w, dd, hh)
        soup.add(v, f, "building", rng.uniform(0.08, 0.45))
    if rng.random() < 0.5:  # low wall/fence-like plinth
        v, f = _box((x0 + x1) / 2, s * (yf - 0.1), z + 0.25, x1 - x0, 0.2, 0.5)
        soup.add(v, f, "building", refl * 0.9)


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
                _terrain(soup, rng, a, b, y0, y1, hc - 0.03, role=role,
                         rough=0.02 if sd.plaza else 0.05)
            # background terrain behind everything, visible through gaps between buildings
            y0, y1 = sorted((s * e2, s * (e2 + 35.0)))
            _terrain(soup, rng, a, b, y0, y1, hc - 0.05, cell=4.0, rough=0.08)
            yf = e2 + sd.setback
            x = a + rng.uniform(-5, 5)
            while x < b:
                if rng.random() < sd.density:
                    ln = rng.uniform(8, 35)
                    x1 = min(x + ln, b)
                    if x1 - x > 3:
                        _building(soup, rng, max(x, a), x1, yf + rng.uniform(-0.5, 0.8), s,
                                  rng.uniform(3.5, sd.max_h), rng.uniform(8, 15), hc - 0.05)
                    x = x1 + rng.uniform(0, 1.0)
                else:
                    ln = rng.uniform(4, 20)
                    x1 = min(x + ln, b)
                    xl = max(x, a)
                    u = rng.random()
                    if u < 0.4 and x1 - xl > 1:
                        hf = rng.uniform(0.8, 2.2)
                        v, f = _box((xl + x1) / 2, s * (yf + rng.uniform(-1, 1)), hc + hf / 2,
                                    x1 - xl, 0.06, hf)
                        soup.add(v, f, "fence", rng.uniform(0.15, 0.4))
                    elif u < 0.75 and x1 - xl > 2:
                        _hedge(soup, rng, xl, x1, s * (yf + 0.5), hc, rng.uniform(0.8, 1.6))
                    for _ in range(rng.poisson(2.5 if style != "urban" else 1.2)):
                        _tree(soup, rng, rng.uniform(xl, x1), s * (yf + rng.uniform(2, 15)), hc)
                    x = x1
            # street trees, bushes, lamps and signs along this side
            if rng.random() < (0.85 if style != "urban" else 0.55):
                spacing = rng.uniform(8, 16)
                yt = e1 + min(sd.green_w / 2, 1.5) if sd.green_w > 0 else e1 - 0.8
                for x in np.arange(a + rng.uniform(0, spacing), b, spacing):
                    if rng.random() < 0.85:
                        _tree(soup, rng, x + rng.normal(0, 0.5), s * yt, hc)
            if sd.green_w > 1.5 and rng.random() < 0.4:
                # hedge rows and shrubs right behind the sidewalk (very common in KITTI)
                xh = a
                while xh < b - 2:
                    lh = rng.uniform(4, 25)
                    if rng.random() < 0.6:
                        _hedge(soup, rng, xh, min(xh + lh, b), s * (e1 + 0.8), hc,
                               rng.uniform(0.7, 1.4))
                    xh += lh + rng.uniform(1, 8)
            if sd.green_w > 1.5:
                for _ in range(rng.poisson(0.1 * (b - a))):
                    _bush(soup, rng, rng.uniform(a, b), s * rng.uniform(e1 + 0.5, e2 - 0.3), hc,
                          rng.uniform(0.4, 1.4))
            lamp_sp = rng.uniform(20, 40)
            for x in np.arange(a + rng.uniform(0, lamp_sp), b, lamp_sp):
                v, f = _cyl(x, s * (e0 + 0.5), hc, rng.uniform(0.08, 0.15), rng.uniform(5, 9), n=8)
                soup.add(v, f, "pole", rng.uniform(0.05, 0.5))
            for _ in range(rng.poisson(0.025 * (b - a))):
                x = rng.uniform(a, b)
                hp = rng.uniform(2.0, 3.2)
                v, f = _cyl(x, s * (e0 + 0.35), hc, 0.04, hp, n=6)
                soup.add(v, f, "pole", 0.35)
                if rng.random() < 0.5:
                    v, f = _box(x, s * (e0 + 0.35), hc + hp + 0.3, 0.05, 0.7, 0.6)
                else:
                    v, f = _cyl(x - 0.03, s * (e0 + 0.35), hc + hp + 0.3, 0.35, 0.05, n=10,
                                axis="x")
                soup.add(v, f, "sign", rng.uniform(0.75, 0.98))
            # pedestrians, parked bikes and motorcycles
            for _ in range(rng.poisson(0.012 * (b - a))):
                yp = s * rng.uniform(e0 + 0.4, max(e1, e0 + 1.5))
                soup.obj(_person_template(), rng.uniform(a, b), yp,
                         rng.uniform(0, 2 * np.pi), "person", [rng.uniform(0.15, 0.45)],
                         scale=rng.uniform(0.88, 1.08), z=hc)
            for _ in range(rng.poisson(0.006 * (b - a))):
                soup.obj(_twowheeler_template("bicycle"), rng.uniform(a, b), s * (e1 - 0.4),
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
                        ln = _car(soup, rng, x + 2.6, s * (yc + rng.normal(0, 0.1)), yaw, "car")
                        x += ln + rng.uniform(0.6, 2.0)
                    elif u < cfg.parked_prob + 0.04:
                        soup.obj(_twowheeler_template("motorcycle"), x + 1, s * yc, yaw,
                                 "motorcycle", _vehicle_refl(rng))
                        x += 2.5
                    elif u < cfg.parked_prob + 0.055:
                        soup.obj(_box_vehicle_template("truck"), x + 4, s * (yc - 0.2), yaw,
                                 "truck", _vehicle_refl(rng), scale=rng.uniform(0.85, 1.1))
                        x += 9
                    else:
                        x += rng.uniform(2, 8)


def _street_road_only(soup, rng, hw, xr):
    # the crossing's other half; the junction itself belongs to the main road
    soup.quad(xr[0], xr[1], -hw, hw, 0.0, "road", rng.uniform(0.36, 0.46))


def _free(occupied, lane, x0, x1):
    return all(not (lane == ln and x0 < b and x1 > a) for ln, a, b in occupied)


def generate_scan(config: WorldConfig, seed: int) -> Scan:
    """Build a random street scene from ``seed`` and ray-cast it with ``config.sensor``."""
    return _generate(config, seed)[0]


def _generate(config: WorldConfig, seed: int):
    rng = np.random.default_rng(seed)
    tax = config.taxonomy_obj
    roles = {r: tax.raw_id(n) for r, n in _ROLE_NAMES[config.world].items()}
    soup = _Soup(roles)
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
    _novel(soup, rng, config, hw, lane_c, occupied)
    n_moving = rng.poisson(config.moving_cars)
    for _ in range(n_moving + 12):
        if n_moving <= 0:
            break
        lane = int(rng.integers(n_lanes))
        x = rng.uniform(-60, 60)
        if _free(occupied, lane, x - 4, x + 4):
            occupied.append((lane, x - 4, x + 4))
            yaw = 0.0 if lane_c[lane] < 0 else np.pi  # right-hand traffic
            _car(soup, rng, x, lane_c[lane] + rng.normal(0, 0.2), yaw + rng.normal(0, 0.02),
                 "moving_car")
            n_moving -= 1
    if rng.random() < 0.12:
        lane = int(rng.integers(n_lanes))
        x = rng.uniform(-50, 50)
        if _free(occupied, lane, x - 6, x + 6):
            occupied.append((lane, x - 6, x + 6))
            soup.obj(_box_vehicle_template(str(rng.choice(["truck", "truck_long"]))), x,
                     lane_c[lane], rng.choice([0.0, np.pi]), "truck", _vehicle_refl(rng))
    if rng.random() < 0.2:  # a cyclist at the kerb edge of an outer lane
        lane = int(rng.choice([0, n_lanes - 1]))
        x = rng.uniform(-35, 35)
        s = -1 if lane_c[lane] < 0 else 1
        if _free(occupied, lane, x - 1.5, x + 1.5):
            occupied.append((lane, x - 1.5, x + 1.5))
            soup.obj(_twowheeler_template("bicyclist"), x, s * (hw - 0.7),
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


def _novel(soup, rng, config, hw, lane_c, occupied):
    """Rare novel objects near the street, sized and built like their old look-alikes."""
    if config.world == "kitti":
        n = 0 if rng.random() >= config.novel_rate else (2 if rng.random() < 0.3 else 1)
        for _ in range(n):
            kind = str(rng.choice(config.novel_kinds, p=[0.4, 0.15, 0.25, 0.2]))
            x = rng.choice([-1, 1]) * rng.uniform(10, 45)
            # driving, or stopped at the kerb lane (bus stop, caravan/trailer left on the road)
            lane = int(rng.choice([0, len(lane_c) - 1])) if rng.random() < 0.5 else int(
                rng.integers(len(lane_c)))
            ln = {"bus": 14.0, "tram": 29.0, "caravan": 8.5, "trailer": 9.5}[kind]
            for _try in range(4):
                if _free(occupied, lane, x - ln / 2, x + ln / 2):
                    break
                x = rng.choice([-1, 1]) * rng.uniform(8, 45)
            else:
                continue
            occupied.append((lane, x - ln / 2, x + ln / 2))
            y = lane_c[lane] + rng.normal(0, 0.2)
            yaw = 0.0 if lane_c[lane] < 0 else np.pi
            tmpl = _box_vehicle_template(kind)
            soup.obj(tmpl, x, y, yaw + rng.normal(0, 0.02), kind, _vehicle_refl(rng),
                     scale=rng.uniform(0.9, 1.08))
        return
    # nuScenes: each novel class appears in its own share of scans, in a kerb lane
    def reserve(length, near, far):
        for _try in range(4):
            side = int(rng.integers(2))
            lane = 0 if side == 0 else len(lane_c) - 1
            x0 = rng.choice([-1, 1]) * rng.uniform(near, far)
            if _free(occupied, lane, x0 - 1, x0 + length + 1):
                occupied.append((lane, x0 - 1, x0 + length + 1))
                return lane, x0, (-1 if lane_c[lane] < 0 else 1)
        return None

    if rng.random() < config.novel_rate:  # barrier rows (road works, lane closures)
        seg = rng.uniform(1.5, 2.5)
        k = int(rng.integers(3, 9))
        got = reserve(k * (seg + 0.1), 6, 30)
        if got:
            lane, x0, s = got
            v, f = _hexa(-seg / 2, seg / 2, 0.55, 0.0, -seg / 2, seg / 2, 0.25, 0.85)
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
                soup.obj(_cone_template(), x0 + j * step, s * (hw - rng.uniform(0.3, 1.5)), 0.0,
                         "cone", [0.55, 0.9])
    for kind in ("construction", "trailer"):
        if rng.random() < 0.5 * config.novel_rate:
            got = reserve(8.0, 8, 35)
            if got:
                lane, x0, s = got
                soup.obj(_box_vehicle_template(kind), x0 + 4, lane_c[lane],
                         0.0 if s < 0 else np.pi, kind, _vehicle_refl(rng),
                         scale=rng.uniform(0.85, 1.05))
    if rng.random() < 0.3:  # buses are an old class in nuScenes
        lane = int(rng.integers(len(lane_c)))
        x = rng.uniform(-40, 40)
        if _free(occupied, lane, x - 7, x + 7):
            occupied.append((lane, x - 7, x + 7))
            soup.obj(_box_vehicle_template("bus"), x, lane_c[lane],
                     0.0 if lane_c[lane] < 0 else np.pi, "bus", _vehicle_refl(rng))


@cache
def _cone_template():
    base = _box(0, 0, 0.02, 0.4, 0.4, 0.04)
    body = _cyl(0, 0, 0.04, 0.16, 0.66, n=10, r_top=0.03)
    stripe = _cyl(0, 0, 0.35, 0.105, 0.12, n=10, r_top=0.09)
    return _merge([(*base, T_BODY), (*body, T_BODY), (*stripe, 1)])
