"""Unknown object synthesis (paper Sec. 4.2, input of Eq. 4).

Instances of the classes K_syn are picked with probability p_syn and resized
around their centre by a factor from U[0.25, 0.5] or U[1.5, 3] (each range
with probability 1/2); their points become the unknown class. Vectorised over
instances: only the K_syn points are touched, so a 120k-point scan costs well
under a millisecond.

Decisions against the reference code (docs/decisions.md, "Training"):

* instances are selected by their full-width instance id (the reference
  truncated ids to 8 bits, which merges objects);
* ``mode="plain"`` scales x, y and z around the point mean, as the paper and
  the reference code do (shrunk objects float, grown ones sink into the road);
  ``mode="ground"`` scales z around the object's lowest point instead, so the
  resized object keeps standing on the ground.

``mode="insert"`` (beyond the paper, in the spirit of LiON's diverse outliers) keeps the
picked instances and, for each, ray-casts a new shape into the scan instead: a box,
cylinder or cone of the instance's size times the drawn factor, standing on a ground point
at about the instance's range. Every point whose ray meets the shape before its own return
becomes the shape's hit (occlusion-consistent: what lies behind the new surface is
replaced). Rays that had no return (the sky) stay empty, so a tall shape seen against the
sky lacks its top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real_mini.data.taxonomy import UNKNOWN
from real_mini.errors import ConfigError

SHRINK = (0.25, 0.5)
GROW = (1.5, 3.0)
#: the modes that move the picked instances' own points (the course's resize widget)
RESIZE_MODES = ("plain", "ground")
MODES = (*RESIZE_MODES, "insert")
#: classes an inserted shape may stand on (those of the split's old classes)
GROUND = ("road", "parking", "sidewalk", "other-ground", "terrain", "driveable_surface",
          "other_flat")


@dataclass
class Synthesis:
    points: np.ndarray  # (N, 4) float32, resized objects in place
    labels: np.ndarray  # (N,) int64 model ids, synthesized points set to UNKNOWN
    mask: np.ndarray  # (N,) bool: P_syn
    scales: np.ndarray  # (k,) factor of each synthesized instance
    instances: np.ndarray  # (k,) their instance ids, in the order of ``scales``


def synthesize_unknowns(
    points: np.ndarray,
    labels: np.ndarray,
    instance: np.ndarray,
    syn_classes: list[int] | np.ndarray,
    rng: np.random.Generator,
    p_syn: float = 0.5,
    min_points: int = 20,
    mode: str = "plain",
    shrink: tuple[float, float] = SHRINK,
    grow: tuple[float, float] = GROW,
    ground_classes: list[int] | np.ndarray = (),
) -> Synthesis:
    """Resize random K_syn instances into pseudo-unknown objects (``mode="insert"``: insert a
    new shape per picked instance, standing on a point of ``ground_classes``).

    ``labels`` are model ids and ``syn_classes`` the model ids of K_syn;
    instances with fewer than ``min_points`` points are never picked (too few
    points to keep an object's shape). ``shrink`` and ``grow`` are the two
    ranges of the factor (the paper's by default).
    """
    if mode not in MODES:
        raise ConfigError(f"synthesis mode {mode!r} unknown; use one of {MODES}")
    if not 0.0 <= p_syn <= 1.0:
        raise ConfigError(f"p_syn must be in [0, 1], got {p_syn}")
    for name, (lo, hi) in (("shrink", shrink), ("grow", grow)):
        if not 0.0 < lo <= hi:
            raise ConfigError(f"{name} range must be 0 < low <= high, got ({lo}, {hi})")
    cand = np.flatnonzero(np.isin(labels, syn_classes) & (instance > 0))
    empty = Synthesis(points, labels, np.zeros(len(labels), bool), np.zeros(0, np.float32),
                      np.zeros(0, np.int64))
    if cand.size == 0:
        return empty
    ids, inv, counts = np.unique(instance[cand], return_inverse=True, return_counts=True)
    picked = (rng.random(ids.size) < p_syn) & (counts >= min_points)
    if not picked.any():
        return empty
    is_grow = rng.random(ids.size) < 0.5
    lo = np.where(is_grow, grow[0], shrink[0])
    hi = np.where(is_grow, grow[1], shrink[1])
    scale = (lo + (hi - lo) * rng.random(ids.size)).astype(np.float32)

    sel = picked[inv]
    if mode == "insert":
        out, mask = insert_shapes(points, cand[sel], inv[sel], scale, labels, ground_classes,
                                  rng)
        new_labels = np.where(mask, UNKNOWN, labels)
        return Synthesis(out, new_labels, mask, scale[picked], ids[picked].astype(np.int64))
    out = resize_objects(points, cand[sel], inv[sel], scale, mode)
    new_labels = labels.copy()
    new_labels[cand[sel]] = UNKNOWN
    mask = np.zeros(len(labels), bool)
    mask[cand[sel]] = True
    return Synthesis(out, new_labels, mask, scale[picked], ids[picked].astype(np.int64))


def resize_objects(points: np.ndarray, idx: np.ndarray, group: np.ndarray, scale: np.ndarray,
                   mode: str = "plain") -> np.ndarray:
    """Scale each object's points about its centre; returns a copy of ``points``.

    ``idx`` are the points to move, ``group`` (same length) the object of each
    (0..k-1) and ``scale`` (k,) its factor. ``mode="plain"`` scales about the
    point mean, ``"ground"`` about the mean footprint at the lowest point, so
    the object keeps touching the ground.
    """
    if mode not in RESIZE_MODES:
        raise ConfigError(f"resize mode {mode!r} unknown; use one of {RESIZE_MODES}")
    k = len(scale)
    xyz = points[idx, :3].astype(np.float64)
    n = np.bincount(group, minlength=k)[:, None].clip(min=1)
    centre = np.stack([np.bincount(group, xyz[:, d], k) for d in range(3)], 1) / n
    if mode == "ground":
        zmin = np.full(k, np.inf)
        np.minimum.at(zmin, group, xyz[:, 2])
        centre[:, 2] = zmin
    s = np.asarray(scale)[group][:, None]
    out = points.copy()
    out[idx, :3] = (centre[group] + s * (xyz - centre[group])).astype(np.float32)
    return out


def random_shape(rng: np.random.Generator, size: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a box, upright cylinder or cone about ``size`` metres across,
    standing on z = 0 around the origin, at a random yaw."""
    from real_mini.data.meshes import box, cyl

    width, height = size * rng.uniform(0.3, 1.0), size * rng.uniform(0.3, 1.2)
    kind = rng.integers(3)
    if kind == 0:
        v, f = box(0.0, 0.0, height / 2, size, width, height)
    else:
        v, f = cyl(0.0, 0.0, 0.0, size / 2, height, n=12, r_top=None if kind == 1 else 0.0)
    a = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return v @ rot.T, f


def insert_shapes(points: np.ndarray, idx: np.ndarray, group: np.ndarray, scale: np.ndarray,
                  labels: np.ndarray, ground_classes, rng: np.random.Generator,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast one new shape per object of ``group`` into the scan (sensor at the origin);
    returns the new points and the mask of the points the shapes replaced.

    Object j's shape is :func:`random_shape` of its horizontal extent times ``scale[j]``, on
    a random point of ``ground_classes`` within 2 m of its horizontal range (objects with no
    such point get none)."""
    import open3d as o3d

    xyz = points[:, :3].astype(np.float64)
    rng_xy = np.linalg.norm(xyz[:, :2], axis=1)
    ground = np.flatnonzero(np.isin(labels, ground_classes))
    verts, tris, n = [], [], 0
    for j in range(len(scale)):
        obj = xyz[idx[group == j]]
        if ground.size == 0 or len(obj) == 0:
            continue
        r = float(np.linalg.norm(obj[:, :2].mean(0)))
        near = ground[np.abs(rng_xy[ground] - r) < 2.0]
        if near.size == 0:
            continue
        extent = float(np.ptp(obj[:, :2], axis=0).max())
        v, f = random_shape(rng, max(extent * float(scale[j]), 0.2))
        verts.append(v + xyz[rng.choice(near)])
        tris.append(f + n)
        n += len(v)
    mask = np.zeros(len(points), bool)
    if not verts:
        return points, mask
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),
                        o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)))
    dist = np.linalg.norm(xyz, axis=1)
    dirs = xyz / np.maximum(dist, 1e-6)[:, None]
    rays = np.concatenate([np.zeros_like(dirs), dirs], 1).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    mask = t_hit < dist - 0.05  # the shape is in front of the point's own return
    out = points.copy()
    out[mask, :3] = (dirs[mask] * t_hit[mask, None]).astype(np.float32)
    out[mask, 3] = rng.uniform(0.05, 0.6)  # one remission for all the inserted surfaces
    return out, mask
