"""Unknown objects inserted by ray casting: a further synthesis beyond the paper's resizing.

Sec. 4.2 of the paper makes unknowns by resizing known objects, so every
synthetic unknown is a car (or bus, truck) at another scale. Here random
shapes that no class resembles (1-3 trimesh primitives: boxes, cylinders,
capsules, cones, spheres) stand on the ground of a scan and are seen through the
sensor, in the spirit of LiON (Li et al., AAAI 2025, whose diverse synthetic
outliers doubled REAL's SemanticKITTI AUPR):

* the ray of every point of the scan that points at an object is cast against
  it with Open3D: a point behind the new surface is replaced by the hit (or
  lost, when that return drops), a point in front of it stays, so the object
  occludes the scene as a real one would;
* the sensor's beam grid is cast where the scan has no return (sky, dropped
  beams), so an object against the sky is not cut off at the horizon.

Hits get the sensor's remission, drop-out and range noise
(:func:`real_mini.data.sensor.returns`) and the label unknown (class 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh

from real_mini.data.sensor import SensorConfig, beam_directions, beam_elevations, returns
from real_mini.data.taxonomy import UNKNOWN

#: objects a scan can receive; each appears with probability p_syn
MAX_OBJECTS = 4
FOOTPRINT = (0.4, 6.0)  # m, the longer side, log-uniform
HEIGHT = (0.3, 3.5)  # m, log-uniform
RANGE = (4.0, 40.0)  # m from the sensor, of the ground point an object stands on


@dataclass
class Insertion:
    points: np.ndarray  # (M, 4) float32: the scan with the objects in it
    labels: np.ndarray  # (M,) int64 model ids, the objects' points UNKNOWN
    mask: np.ndarray  # (M,) bool: the objects' points (part of P_syn)
    objects: int  # how many objects were placed


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def random_object(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a random shape of 1-3 primitives, centred on the z axis and
    standing on z = 0, scaled to a random footprint and height."""
    parts = []
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(5))
        a, b = rng.uniform(0.2, 1.0, 2)
        if kind == 0:
            m = trimesh.creation.box(extents=rng.uniform(0.2, 1.0, 3))
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=a / 2, height=b, sections=12)
        elif kind == 2:
            m = trimesh.creation.capsule(height=b, radius=a / 3, count=[8, 8])
        elif kind == 3:
            m = trimesh.creation.cone(radius=a / 2, height=b, sections=12)
        else:
            m = trimesh.creation.icosphere(subdivisions=1, radius=a / 2)
        if rng.random() < 0.3:  # lying on its side
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        m.apply_translation(rng.uniform(-0.4, 0.4, 3))
        parts.append(m)
    mesh = trimesh.util.concatenate(parts)
    v = np.asarray(mesh.vertices, np.float64)
    lo, hi = v.min(0), v.max(0)
    length = _log_uniform(rng, *FOOTPRINT)
    size = np.array([length, length * rng.uniform(0.3, 1.0), _log_uniform(rng, *HEIGHT)])
    v = (v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) * size / np.maximum(hi - lo, 1e-6)
    return v, np.asarray(mesh.faces, np.int64)


def _angles(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (radians) of directions or points (n, 3)."""
    return np.arctan2(d[:, 1], d[:, 0]), np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))


def _in_window(az: np.ndarray, el: np.ndarray, windows: list[tuple[float, ...]],
               margin: float = 0.0) -> np.ndarray:
    """Which directions fall in any object's (centre azimuth, half width, el low, el high),
    widened by ``margin`` radians."""
    inside = np.zeros(az.shape, bool)
    for centre, half, lo, hi in windows:
        dz = np.abs((az - centre + np.pi) % (2 * np.pi) - np.pi)  # wrap-safe
        inside |= (dz <= half + margin) & (el >= lo - margin) & (el <= hi + margin)
    return inside


def _grid_window(sensor: SensorConfig, windows: list[tuple[float, ...]]) -> np.ndarray:
    """Indices of the beam-grid rays (ring * n_azimuth + column) in any object's window."""
    step = 2 * np.pi / sensor.n_azimuth
    el = beam_elevations(sensor)
    cells = []
    for centre, half, lo, hi in windows:
        cols = np.arange(np.floor((centre - half) / step), np.ceil((centre + half) / step) + 1)
        rings = np.flatnonzero((el >= lo) & (el <= hi))
        cells.append((rings[:, None] * sensor.n_azimuth
                      + (cols.astype(np.int64) % sensor.n_azimuth)[None]).ravel())
    return np.unique(np.concatenate(cells))


def insert_objects(
    points: np.ndarray,
    labels: np.ndarray,
    ground_ids: list[int] | np.ndarray,
    sensor: SensorConfig,
    rng: np.random.Generator,
    p_syn: float = 0.5,
    synthesized: np.ndarray | None = None,
) -> Insertion:
    """Insert up to :data:`MAX_OBJECTS` random objects (each with probability ``p_syn``) into a
    scan, standing on points whose model id is in ``ground_ids``, seen by ``sensor``.

    ``synthesized`` marks points that are already unknowns (resized objects); the returned
    mask keeps them."""
    points = np.asarray(points, np.float32)
    before = np.zeros(len(labels), bool) if synthesized is None else synthesized
    none = Insertion(points, labels, before, 0)
    n_obj = int(rng.binomial(MAX_OBJECTS, p_syn))
    rng_xy = np.hypot(points[:, 0], points[:, 1])
    ground = np.flatnonzero(np.isin(labels, ground_ids)
                            & (rng_xy >= RANGE[0]) & (rng_xy <= RANGE[1]))
    if n_obj == 0 or ground.size == 0:
        return none

    scene = o3d.t.geometry.RaycastingScene()
    windows, reflectivity = [], []
    for g in rng.choice(ground, n_obj):
        v, f = random_object(rng)
        yaw = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        v = v @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        v += points[g, :3].astype(np.float64) - [0, 0, 0.05]  # its base a little in the ground
        az, el = _angles(v)
        centre = float(np.arctan2(v[:, 1].mean(), v[:, 0].mean()))
        half = float(np.abs(np.angle(np.exp(1j * (az - centre)))).max())
        if half > np.pi / 3:  # too close to the sensor to have a silhouette
            continue
        scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                            o3d.core.Tensor(f.astype(np.uint32)))
        windows.append((centre, half, float(el.min()), float(el.max())))
        reflectivity.append(rng.uniform(0.05, 0.8))
    if not windows:
        return none
    reflectivity = np.asarray(reflectivity, np.float32)

    # the scan's own rays: points behind an object become its hits (or vanish)
    step = 2 * np.pi / sensor.n_azimuth
    az, el = _angles(points[:, :3])
    near = np.flatnonzero(_in_window(az, el, windows, margin=step))
    r = np.linalg.norm(points[near, :3], axis=1)
    d = points[near, :3] / np.maximum(r, 1e-6)[:, None]
    t, geom, normal = _cast(scene, d)
    front = t < r
    behind, d_b, t_b, g_b, n_b = near[front], d[front], t[front], geom[front], normal[front]

    # the beam grid where the scan has no return: the cells no point of the window falls in
    beams = np.sort(beam_elevations(sensor))
    el_n = el[near]
    ring = np.searchsorted(beams, el_n).clip(1, len(beams) - 1)
    ring -= (el_n - beams[ring - 1]) < (beams[ring] - el_n)  # the nearer of the two beams
    ring = len(beams) - 1 - ring  # ring 0 is the top beam
    col = np.round(np.mod(az[near], 2 * np.pi) / step).astype(np.int64) % sensor.n_azimuth
    cells = _grid_window(sensor, windows)
    empty = cells[~np.isin(cells, ring * sensor.n_azimuth + col)]
    grid = beam_directions(sensor)[empty]
    t_e, g_e, n_e = _cast(scene, grid)
    hit = (t_e > sensor.min_range) & (t_e < sensor.max_range)
    grid, t_e, g_e, n_e = grid[hit], t_e[hit], g_e[hit], n_e[hit]

    dirs = np.concatenate([d_b, grid])
    t_all = np.concatenate([t_b, t_e])
    cos_inc = np.abs(np.einsum("ij,ij->i", dirs, np.concatenate([n_b, n_e])))
    _, el_all = _angles(dirs)
    keep, r_new, rem = returns(sensor, t_all, cos_inc, reflectivity[np.concatenate([g_b, g_e])],
                               np.degrees(el_all).astype(np.float32), rng)
    new = np.concatenate([dirs[keep] * r_new[:, None], rem[:, None]], axis=1).astype(np.float32)

    stay = np.ones(len(points), bool)
    stay[behind] = False
    out = np.concatenate([points[stay], new])
    out_labels = np.concatenate([labels[stay], np.full(len(new), UNKNOWN, labels.dtype)])
    mask = np.concatenate([before[stay], np.ones(len(new), bool)])
    return Insertion(out, out_labels, mask, len(windows))


def _cast(scene: o3d.t.geometry.RaycastingScene, d: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range, object index, normal) of rays from the sensor along ``d``; range inf on a miss."""
    rays = np.concatenate([np.zeros_like(d), d], axis=1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    geom = hit["geometry_ids"].numpy().astype(np.int64)
    t = hit["t_hit"].numpy()
    return t, np.where(np.isfinite(t), geom, 0), hit["primitive_normals"].numpy()
