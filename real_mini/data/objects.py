"""Object templates (vehicles, people, two-wheelers, trees, cones) and their placement.

Templates are built once and cached: (vertices, triangles, per-triangle tag),
where the tag picks a reflectivity (body paint, glass, wheel, light, second
part). The ``place_*`` functions put randomised copies into a :class:`Soup`.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from real_mini.data.meshes import box, cyl, grid_faces, hexa, ico, merge

# Tags of template triangles: what material they are and which role-part they belong to.
T_BODY, T_GLASS, T_WHEEL, T_LIGHT, T_SECOND = 0, 1, 2, 3, 4


def _wheels(xs, half_w, r, width, n=10):
    out = []
    for x in xs:
        for s in (-1, 1):
            v, f = cyl(x, s * (half_w - width / 2), r, r, width, n=n, axis="y")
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
    parts = [(*hexa(-L / 2, L / 2, W, clear, -L / 2 + 0.05, L / 2 - 0.1, W * 0.98, belt), T_BODY)]
    if kind == "van":
        parts.append((*hexa(-L / 2, L / 2 - 0.9, W * 0.98, belt, -L / 2, L / 2 - 1.6, W * 0.92, H),
                      T_GLASS))
    elif kind == "pickup":
        parts.append((*hexa(-0.2, 1.4, W * 0.96, belt, 0.0, 1.0, W * 0.85, H), T_GLASS))
        parts.append((*box(-1.6, 0, belt + 0.15, 2.0, W, 0.3), T_BODY))
    else:
        back = -L / 2 + (0.55 if kind == "suv" else 0.9)
        front = L / 2 - (1.3 if kind == "suv" else 1.5)
        tb = back + (0.15 if kind == "suv" else 0.45)
        parts.append((*hexa(back, front, W * 0.96, belt, tb, front - 0.8, W * 0.8, H), T_GLASS))
    parts.append((*box(L / 2 - 0.02, 0, belt - 0.12, 0.04, W * 0.8, 0.12), T_LIGHT))
    parts += _wheels((-L / 2 + 0.8, L / 2 - 0.85), W / 2 + 0.02, wr, 0.22)
    return merge(parts)


@cache
def box_vehicle_template(kind: str):
    """Trucks and the box-bodied novel vehicles share one construction (cab/body + wheels)."""
    parts = []
    if kind in ("truck", "truck_long"):
        L = 7.5 if kind == "truck" else 10.0
        W, H = 2.45, 3.4
        parts.append((*hexa(L / 2 - 2.2, L / 2, W, 0.6, L / 2 - 2.2, L / 2 - 0.3, W * 0.95, 2.9),
                      T_BODY))
        parts.append((*box(L / 2 - 0.3, 0, 2.2, 0.5, W * 0.9, 1.0), T_GLASS))
        parts.append((*box(-0.25 - 1.1 + 0.05, 0, 0.6 + (H - 0.6) / 2 + 0.3, L - 2.5, W, H - 0.6),
                      T_BODY))
        parts += _wheels((L / 2 - 1.3, -L / 2 + 2.4, -L / 2 + 1.3), W / 2, 0.5, 0.35)
    elif kind == "bus":
        L, W, H = 12.0, 2.55, 3.1
        parts.append((*hexa(-L / 2, L / 2, W, 0.35, -L / 2, L / 2 - 0.15, W, H), T_BODY))
        parts.append((*box(0.2, 0, 2.0, L - 1.4, W + 0.02, 1.1), T_GLASS))
        parts.append((*box(L / 2 - 0.05, 0, 2.0, 0.12, W * 0.9, 1.6), T_GLASS))
        parts += _wheels((L / 2 - 2.6, -L / 2 + 3.0), W / 2 + 0.02, 0.5, 0.3)
    elif kind == "tram":
        L, W, H = 27.0, 2.65, 3.4
        for x0 in (-L / 2, -L / 6, L / 6):  # three articulated sections
            parts.append((*hexa(x0 + 0.2, x0 + L / 3 - 0.2, W, 0.45, x0 + 0.2, x0 + L / 3 - 0.2,
                                 W * 0.95, H), T_BODY))
            parts.append((*box(x0 + L / 6, 0, 2.2, L / 3 - 1.4, W + 0.02, 1.2), T_GLASS))
            parts += _wheels((x0 + 1.6, x0 + L / 3 - 1.6), W / 2 - 0.1, 0.38, 0.2)
        parts.append((*box(L / 2 - 0.6, 0, H + 0.3, 2.0, 0.6, 0.6), T_BODY))  # pantograph base
    elif kind == "caravan":
        L, W, H = 6.0, 2.3, 2.65
        parts.append((*hexa(-L / 2, L / 2, W, 0.45, -L / 2 + 0.1, L / 2 - 0.5, W * 0.98, H),
                      T_BODY))
        parts.append((*box(-0.5, 0, 1.7, 1.0, W + 0.02, 0.6), T_GLASS))
        parts.append((*box(L / 2 + 0.6, 0, 0.45, 1.2, 0.12, 0.12), T_BODY))  # drawbar
        parts += _wheels((0.0,), W / 2 + 0.02, 0.34, 0.22)
    elif kind == "trailer":
        L, W, H = 7.0, 2.45, 3.3
        parts.append((*box(0, 0, 0.95 + (H - 0.95) / 2, L, W, H - 0.95), T_BODY))
        parts.append((*box(L / 2 + 0.7, 0, 0.9, 1.4, 0.15, 0.15), T_BODY))
        parts += _wheels((-L / 2 + 1.0, -L / 2 + 2.1), W / 2, 0.48, 0.32)
    elif kind == "construction":
        L, W, H = 7.0, 2.5, 3.0
        parts.append((*hexa(L / 2 - 2.2, L / 2, W, 0.7, L / 2 - 2.2, L / 2 - 0.3, W * 0.95, 3.0),
                      T_BODY))
        parts.append((*box(-1.1, 0, 1.1, L - 2.3, W, 0.9), T_BODY))  # chassis/tipper base
        parts.append((*hexa(-L / 2, L / 2 - 2.4, W * 0.6, 1.5, -L / 2 + 0.5, 0.0, W * 0.5, 2.3),
                      T_SECOND))  # hopper / slewing body
        boom = box(0, 0, 0, 6.0, 0.45, 0.45)
        c, s = np.cos(np.radians(35)), np.sin(np.radians(35))
        bv = boom[0] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) + [-1.0, 0, 3.6]
        parts.append((bv, boom[1], T_SECOND))  # crane arm
        parts.append((*hexa(1.0, 2.2, 1.8, 5.0, 0.8, 2.6, 1.8, 6.0), T_SECOND))  # bucket
        parts += _wheels((L / 2 - 1.2, -L / 2 + 1.2, -L / 2 + 2.3), W / 2 + 0.05, 0.6, 0.45)
    else:  # pragma: no cover - programming error
        raise KeyError(kind)
    return merge(parts)


@cache
def person_template(pose: str = "walk"):
    """Legs, torso, arms and head; height 1.75 m before scaling."""
    parts = [
        (*box(0.05, -0.11, 0.43, 0.16, 0.15, 0.86), T_BODY),
        (*box(-0.06, 0.11, 0.43, 0.16, 0.15, 0.86), T_BODY),
        (*box(0, 0, 1.17, 0.26, 0.44, 0.62), T_BODY),
        (*box(0.03, -0.28, 1.12, 0.12, 0.1, 0.6), T_BODY),
        (*box(-0.03, 0.28, 1.12, 0.12, 0.1, 0.6), T_BODY),
    ]
    hv, hf = ico(0)
    parts.append((hv * [0.11, 0.1, 0.13] + [0, 0, 1.62], hf, T_BODY))
    if pose == "ride":
        v, f, t = merge(parts)
        # lean forward and sit on the saddle (z offset), legs stay roughly vertical
        c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
        v = v @ np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]).T
        return v + [0.0, 0, 0.25], f, t
    return merge(parts)


@cache
def twowheeler_template(kind: str):
    """Bicycle, motorcycle and bicyclist (rider + bicycle share one label in SemanticKITTI)."""
    parts = []
    if kind in ("bicycle", "bicyclist"):
        for x in (-0.52, 0.52):
            v, f = cyl(x, 0, 0.34, 0.34, 0.04, n=12, axis="y")
            parts.append((v, f, T_WHEEL))
        parts += [
            (*box(0.0, 0, 0.55, 0.9, 0.04, 0.05), T_BODY),
            (*box(-0.15, 0, 0.7, 0.05, 0.04, 0.45), T_BODY),
            (*box(0.45, 0, 0.8, 0.05, 0.04, 0.5), T_BODY),
            (*box(0.45, 0, 1.05, 0.06, 0.55, 0.04), T_BODY),
            (*box(-0.18, 0, 0.93, 0.25, 0.12, 0.05), T_BODY),
        ]
        if kind == "bicyclist":
            pv, pf, pt = person_template("ride")
            parts.append((pv * 0.95 + [-0.1, 0, 0.0], pf, T_BODY))
    else:
        for x in (-0.7, 0.7):
            v, f = cyl(x, 0, 0.31, 0.31, 0.12, n=12, axis="y")
            parts.append((v, f, T_WHEEL))
        parts += [
            (*hexa(-0.6, 0.5, 0.35, 0.35, -0.5, 0.4, 0.3, 0.8), T_BODY),
            (*box(-0.35, 0, 0.88, 0.7, 0.28, 0.12), T_GLASS),
            (*box(0.6, 0, 1.0, 0.08, 0.7, 0.05), T_BODY),
        ]
    return merge(parts)


@cache
def _canopy_variants():
    """Leaf canopies: a jittered outer shell with holes over a smaller inner shell.

    Laser beams pass through gaps of real foliage; the holes give that depth scatter.
    """
    rng = np.random.default_rng(1234)
    out = []
    # low-poly on purpose: canopies dominate the triangle count and thus the cast time
    v1, f1 = ico(1)
    v0, f0 = ico(0)
    for _ in range(8):
        vo = v1 * rng.uniform(0.8, 1.2, (len(v1), 1))
        keep = rng.random(len(f1)) > 0.3
        vi = v0 * rng.uniform(0.55, 0.8, (len(v0), 1))
        out.append(merge([(vo, f1[keep], T_BODY), (vi, f0, T_BODY)]))
    return out


@cache
def _bush_variants():
    rng = np.random.default_rng(99)
    v1, f1 = ico(1)
    return [merge([(v1 * rng.uniform(0.75, 1.2, (len(v1), 1)), f1, T_BODY)]) for _ in range(6)]


@cache
def cone_template():
    base = box(0, 0, 0.02, 0.4, 0.4, 0.04)
    body = cyl(0, 0, 0.04, 0.16, 0.66, n=10, r_top=0.03)
    stripe = cyl(0, 0, 0.35, 0.105, 0.12, n=10, r_top=0.09)
    return merge([(*base, T_BODY), (*body, T_BODY), (*stripe, 1)])




def vehicle_refl(rng, body=None):
    # tags: body (paint), glass, wheel, light/plate, second part
    # glossy paint reflects the beam away: most real car returns are dark (KITTI median ~0)
    paint = rng.choice([0.02, 0.05, 0.1, 0.2, 0.35, 0.5], p=[0.3, 0.25, 0.15, 0.12, 0.1, 0.08])
    body = paint if body is None else body
    return [body, 0.03, 0.04, 0.9, 0.3]


_CAR_KINDS = ("compact", "sedan", "suv", "van", "pickup")
_CAR_P = (0.25, 0.35, 0.2, 0.13, 0.07)
_CAR_LEN = {"compact": 3.8, "sedan": 4.6, "suv": 4.7, "van": 5.1, "pickup": 5.3}


def place_car(soup, rng, x, y, yaw, role):
    kind = _CAR_KINDS[rng.choice(len(_CAR_KINDS), p=_CAR_P)]
    soup.obj(_car_template(kind), x, y, yaw, role, vehicle_refl(rng),
             scale=rng.uniform(0.95, 1.05))
    return _CAR_LEN[kind]


def place_tree(soup, rng, x, y, z, small=False):
    h = rng.uniform(0.8, 2.8) if not small else rng.uniform(0.5, 1.2)
    rt = rng.uniform(0.1, 0.28)
    v, f = cyl(x, y, z, rt, h + 0.5, n=8)
    soup.add(v, f, "trunk", rng.uniform(0.3, 0.45))
    r = rng.uniform(1.8, 4.2) if not small else rng.uniform(0.9, 1.6)
    var = _canopy_variants()[rng.integers(8)]
    sc = np.array([r * rng.uniform(0.85, 1.15), r * rng.uniform(0.85, 1.15),
                   r * rng.uniform(0.75, 1.3)])
    soup.obj((var[0] * sc, var[1], var[2]), x, y, rng.uniform(0, 2 * np.pi), "vegetation",
             [rng.uniform(0.38, 0.55)], z=z + h + 0.8 * sc[2])


def place_bush(soup, rng, x, y, z, r):
    var = _bush_variants()[rng.integers(6)]
    sc = np.array([r, r * rng.uniform(0.7, 1.3), r * rng.uniform(0.5, 0.9)])
    soup.obj((var[0] * sc, var[1], var[2]), x, y, rng.uniform(0, 2 * np.pi), "vegetation",
             [rng.uniform(0.35, 0.5)], z=z + 0.3 * sc[2])


def place_hedge(soup, rng, x0, x1, y, z, width):
    n = max(2, int((x1 - x0) / 1.5) + 1)
    xs = np.linspace(x0, x1, n)
    h = rng.uniform(0.8, 2.0)
    # jittered 2-row strip of top vertices gives a bumpy hedge instead of a clean box
    top = h + rng.normal(0, 0.12, (n, 2))
    ys = np.array([y - width / 2, y + width / 2])
    vb = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    vtop = np.c_[vb, z + top.reshape(-1)]
    vbot = np.c_[vb, np.full(len(vb), z)]
    ft = grid_faces(n, 2)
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


def place_terrain(soup, rng, x0, x1, y0, y1, z, role="terrain", cell=2.0, rough=0.06):
    nx = max(2, int((x1 - x0) / cell) + 1)
    ny = max(2, int((y1 - y0) / cell) + 1)
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny), indexing="ij")
    gz = z + rng.normal(0, rough, gx.shape)
    v = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], 1)
    base = 0.5 if role == "terrain" else 0.4
    soup.add(v, grid_faces(nx, ny), role, np.float32(base) + rng.uniform(-0.04, 0.06))


def place_building(soup, rng, x0, x1, yf, s, height, depth, z):
    """Block with a facade at y = s*yf; storeys get slightly different setbacks."""
    refl = rng.uniform(0.3, 0.7)
    yc = s * (yf + depth / 2)
    v, f = box((x0 + x1) / 2, yc, z + height / 2, x1 - x0, depth, height)
    soup.add(v, f, "building", refl)
    # facade details: ground-floor shop fronts, bays, balconies (reflectivity varies: glass)
    n = rng.integers(0, 4)
    for _ in range(n):
        w = rng.uniform(2, min(8.0, x1 - x0))
        xc = rng.uniform(x0 + w / 2, x1 - w / 2)
        zb = rng.uniform(0, max(0.1, height - 3))
        hh = rng.uniform(1.0, min(3.5, height - zb))
        dd = rng.uniform(0.3, 1.2)
        v, f = box(xc, s * (yf - dd / 2), z + zb + hh / 2, w, dd, hh)
        soup.add(v, f, "building", rng.uniform(0.08, 0.45))
    if rng.random() < 0.5:  # low wall/fence-like plinth
        v, f = box((x0 + x1) / 2, s * (yf - 0.1), z + 0.25, x1 - x0, 0.2, 0.5)
        soup.add(v, f, "building", refl * 0.9)



def lane_free(occupied, lane, x0, x1):
    return all(not (lane == ln and x0 < b and x1 > a) for ln, a, b in occupied)
