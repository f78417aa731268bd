"""Spinning-LiDAR model ray-cast with Open3D.

The sensor casts one ray per (beam, azimuth step) in a single
``RaycastingScene.cast_rays`` call and turns the hits into a real-looking scan:
range limit, Gaussian range noise, dropped returns (random, grazing incidence,
dark surfaces, far range), remission from per-triangle reflectivity and the
incidence angle, and the point order of the real sensor (beam by beam, top beam
first, azimuth increasing from +x, like KITTI ``velodyne/*.bin``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d


@dataclass(frozen=True)
class SensorConfig:
    """Geometry and noise of a spinning LiDAR.

    ``beam_blocks`` lists ``(top_deg, bottom_deg, n_beams)`` groups with linear
    spacing inside each group (the HDL-64E has a denser upper block).
    """

    name: str
    beam_blocks: tuple[tuple[float, float, int], ...]
    n_azimuth: int
    mount_height: float
    max_range: float
    min_range: float = 1.0
    range_noise: float = 0.015
    drop_rate: float = 0.02
    grazing_drop: float = 0.5  # extra drop probability at cos(incidence) -> 0
    dark_drop: float = 0.2  # extra drop probability for remission -> 0
    low_beam_loss: float = 0.45  # ego-vehicle occlusion of the lowest beams (KITTI rings 52-63)
    low_beam_deg: float = -19.0
    range_atten: float = 45.0
    remission_noise: float = 0.2  # sigma of the log-normal remission factor

    @property
    def n_beams(self) -> int:
        return int(sum(b[2] for b in self.beam_blocks))


# Velodyne HDL-64E S2 as in KITTI: +2.0 .. -8.33 deg (1/3 deg) and -8.83 .. -24.8 deg (1/2 deg).
HDL64E = SensorConfig(
    name="HDL-64E",
    beam_blocks=((2.0, -8.33, 32), (-8.83, -24.8, 32)),
    n_azimuth=2048,
    mount_height=1.73,
    max_range=100.0,
)
# Velodyne HDL-32E as in nuScenes: +10 .. -30 deg, 4/3 deg spacing, 20 Hz (fewer azimuth steps).
HDL32E = SensorConfig(
    name="HDL-32E",
    beam_blocks=((10.0, -30.0, 32),),
    n_azimuth=1084,
    mount_height=1.84,
    max_range=70.0,
    min_range=1.0,
    range_noise=0.02,
    low_beam_loss=0.0,
)


def beam_elevations(cfg: SensorConfig) -> np.ndarray:
    """Elevation angle (radians) of every beam, top beam first (ring 0)."""
    parts = [np.linspace(top, bottom, n) for top, bottom, n in cfg.beam_blocks]
    return np.radians(np.concatenate(parts))


@lru_cache(maxsize=8)
def _unit_directions(cfg: SensorConfig) -> np.ndarray:
    el = beam_elevations(cfg)
    az = np.arange(cfg.n_azimuth) * (2.0 * np.pi / cfg.n_azimuth)
    e, a = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    return d.reshape(-1, 3).astype(np.float32)


@lru_cache(maxsize=8)
def _beam_el32(cfg: SensorConfig) -> np.ndarray:
    return np.degrees(beam_elevations(cfg)).astype(np.float32)


@lru_cache(maxsize=8)
def _ray_tensor(cfg: SensorConfig) -> o3d.core.Tensor:
    d = _unit_directions(cfg)
    return o3d.core.Tensor(np.ascontiguousarray(np.concatenate([np.zeros_like(d), d], axis=1)))


@dataclass
class SensorReturn:
    """Points kept by the sensor, in its order, with the triangle each one hit."""

    xyz: np.ndarray  # (N, 3) float32, sensor frame
    remission: np.ndarray  # (N,) float32 in [0, 1]
    ring: np.ndarray  # (N,) int16, 0 = top beam
    primitive: np.ndarray  # (N,) int64 index into the triangle soup
    cast_seconds: float = 0.0


def simulate(
    cfg: SensorConfig,
    vertices: np.ndarray,
    triangles: np.ndarray,
    reflectivity: np.ndarray,
    rng: np.random.Generator,
) -> SensorReturn:
    """Ray-cast a triangle soup (sensor frame, sensor at the origin) into a scan.

    ``reflectivity`` is the per-triangle material albedo in [0, 1].
    """
    dirs = _unit_directions(cfg)
    rays = _ray_tensor(cfg)

    t0 = time.perf_counter()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)),
    )
    hit = scene.cast_rays(rays)
    t_hit = hit["t_hit"].numpy()
    prim = hit["primitive_ids"].numpy()
    normals = hit["primitive_normals"].numpy()
    cast_seconds = time.perf_counter() - t0

    # incidence on all rays first: 1-D gathers are much cheaper than (N, 3) ones
    cos_all = np.abs(np.einsum("ij,ij->i", dirs, normals))
    ok = (t_hit < cfg.max_range) & (t_hit > cfg.min_range)  # inf (miss) fails the first test
    idx = np.nonzero(ok)[0]
    r = t_hit[idx]
    cos_inc = cos_all[idx]
    pid = prim[idx].astype(np.int64)

    # Lambert-like falloff, softened because KITTI remission is partly range/angle calibrated;
    # far returns come back weaker (residual range dependence of KITTI remission)
    rem = reflectivity[pid] * (0.6 + 0.4 * cos_inc) / (1.0 + (r / cfg.range_atten) ** 2)
    # log-uniform speckle with the configured sigma (cheaper than a Gaussian draw)
    u = rng.random(idx.size, dtype=np.float32) - 0.5
    rem = np.clip(rem * np.exp((cfg.remission_noise * 3.4641) * u), 0.0, 1.0).astype(np.float32)

    el = _beam_el32(cfg)[idx // cfg.n_azimuth]
    p_drop = (
        cfg.drop_rate
        + cfg.grazing_drop * np.clip(1.0 - cos_inc / 0.12, 0.0, 1.0)
        + cfg.dark_drop * np.clip(1.0 - rem / 0.02, 0.0, 1.0)
        + 0.5 * np.clip((r - 0.7 * cfg.max_range) / (0.3 * cfg.max_range), 0.0, 1.0)
        + cfg.low_beam_loss * np.clip(
            (cfg.low_beam_deg - el) / (cfg.low_beam_deg - _beam_el32(cfg)[-1] + 1e-6), 0.0, 1.0)
    )
    keep = np.nonzero(rng.random(idx.size, dtype=np.float32) >= p_drop)[0]
    idx, r, rem, pid = idx[keep], r[keep], rem[keep], pid[keep]
    r = r + cfg.range_noise * rng.standard_normal(r.size, dtype=np.float32)
    xyz = dirs[idx] * r[:, None]
    ring = (idx // cfg.n_azimuth).astype(np.int16)
    return SensorReturn(xyz=xyz, remission=rem, ring=ring, primitive=pid, cast_seconds=cast_seconds)
