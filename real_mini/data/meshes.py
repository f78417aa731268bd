"""Mesh primitives and the triangle soup a street scene is ray-cast from.

Meshes are numpy vertex / triangle arrays; :class:`Soup` accumulates placed
meshes with a per-triangle semantic role, instance id and reflectivity, and
hands them to :func:`real_mini.data.sensor.simulate` in one call.
"""

from __future__ import annotations

from functools import cache

import numpy as np

#: roles that are objects (things): each placement gets its own instance id
THING_ROLES = frozenset({
    "car", "moving_car", "truck", "bicycle", "motorcycle", "person", "bicyclist", "bus",
    "tram", "caravan", "trailer", "barrier", "construction", "cone",
})



_BOX_F = np.array([
    [0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7],
    [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
], dtype=np.int64)


def hexa(x0, x1, w0, z0, x2, x3, w1, z1, yc=0.0):
    """8-vertex hexahedron: bottom rectangle x0..x1 (width w0) at z0, top x2..x3 (w1) at z1."""
    v = np.array([
        [x0, yc - w0 / 2, z0], [x1, yc - w0 / 2, z0], [x1, yc + w0 / 2, z0], [x0, yc + w0 / 2, z0],
        [x2, yc - w1 / 2, z1], [x3, yc - w1 / 2, z1], [x3, yc + w1 / 2, z1], [x2, yc + w1 / 2, z1],
    ])
    return v, _BOX_F


def box(cx, cy, cz, sx, sy, sz):
    v, f = hexa(-sx / 2, sx / 2, sy, -sz / 2, -sx / 2, sx / 2, sy, sz / 2)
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


def cyl(cx, cy, cz, r, h, n=10, axis="z", r_top=None):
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
def ico(sub: int):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=sub)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def merge(parts):
    """Merge [(v, f, tag)] into one template (V, F, tag per triangle)."""
    vs, fs, tags, n = [], [], [], 0
    for v, f, tag in parts:
        vs.append(np.asarray(v, dtype=np.float64))
        fs.append(f + n)
        tags.append(np.full(len(f), tag, dtype=np.int8))
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(tags)


@cache
def grid_faces(nx: int, ny: int):
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])




class Soup:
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
            if role in THING_ROLES:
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
