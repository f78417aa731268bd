"""A look-at pinhole camera shared by both rendering backends.

Both the Open3D renderer and the numpy fallback take their projection from
:meth:`Camera.basis` and :meth:`Camera.project`, so the same :class:`Camera`
frames a scene identically in either backend (vertical field of view, square
pixels, aspect = width / height of the requested image).

Coordinates are the LiDAR sensor frame: x forward, y left, z up, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


@dataclass(frozen=True)
class Camera:
    """Perspective camera at ``eye`` looking at ``center``; ``fov_deg`` is vertical."""

    eye: Vec3
    center: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    fov_deg: float = 60.0

    def __post_init__(self) -> None:
        if not 1.0 <= float(self.fov_deg) <= 170.0:
            raise ValueError(f"fov_deg must be in [1, 170] degrees, got {self.fov_deg}")
        if np.allclose(self.eye, self.center):
            raise ValueError("camera eye and center coincide; move the eye away from the center")

    # ----------------------------------------------------------------- constructors
    @classmethod
    def birdseye(
        cls,
        xyz: np.ndarray,
        margin: float = 1.05,
        fov_deg: float = 40.0,
        aspect: float = 16 / 9,
        percentile: float = 3.0,
    ) -> Camera:
        """Top-down view (forward +x pointing up in the image) that fits ``xyz``.

        The extent uses the ``percentile``..``100-percentile`` range of x and y
        so that a handful of far-away LiDAR returns do not shrink the scene to
        a dot; pass ``percentile=0`` to fit every point. ``aspect`` is the
        width / height of the image you will render.
        """
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(xyz) == 0:
            return cls(eye=(0.0, 0.0, 50.0), center=(0.0, 0.0, 0.0), up=(1.0, 0.0, 0.0),
                       fov_deg=fov_deg)
        lo = np.percentile(xyz, percentile, axis=0)
        hi = np.percentile(xyz, 100 - percentile, axis=0)
        cx, cy = (lo[:2] + hi[:2]) / 2
        # image vertical <-> world x, image horizontal <-> world y
        half_v = max((hi[0] - lo[0]) / 2, 0.5)
        half_h = max((hi[1] - lo[1]) / 2, 0.5)
        t = math.tan(math.radians(fov_deg) / 2)
        dist = max(half_v / t, half_h / (t * aspect)) * margin
        ground = float(np.percentile(xyz[:, 2], 5))
        top = float(hi[2])
        return cls(
            eye=(float(cx), float(cy), top + dist),
            center=(float(cx), float(cy), ground),
            up=(1.0, 0.0, 0.0),
            fov_deg=fov_deg,
        )

    @classmethod
    def chase(
        cls,
        distance: float = 18.0,
        height: float = 14.0,
        look_ahead: float = 10.0,
        ground_z: float = -1.7,
        fov_deg: float = 60.0,
    ) -> Camera:
        """Third-person view behind and above the sensor at the origin, looking along +x.

        The defaults show a KITTI street about 40 m ahead and 25 m to each side
        with the horizon near the top edge, so little of the image is empty sky.

        ``look_ahead`` is how far in front of the sensor the camera aims, on the
        ground plane ``ground_z`` (about -1.73 m for the KITTI Velodyne).
        """
        return cls(
            eye=(-float(distance), 0.0, float(height)),
            center=(float(look_ahead), 0.0, float(ground_z)),
            up=(0.0, 0.0, 1.0),
            fov_deg=fov_deg,
        )

    @classmethod
    def orbit(
        cls,
        azimuth_deg: float,
        elevation_deg: float,
        distance: float,
        center: Vec3 = (0.0, 0.0, 0.0),
        fov_deg: float = 60.0,
    ) -> Camera:
        """Camera on a sphere around ``center``.

        Azimuth is counter-clockwise from +x seen from above (180 = behind the
        sensor, the chase direction); elevation is above the xy plane.
        """
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        c = np.asarray(center, dtype=np.float64)
        eye = c + distance * np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        return cls(eye=tuple(float(v) for v in eye), center=tuple(float(v) for v in c),
                   up=(0.0, 0.0, 1.0), fov_deg=fov_deg)

    # ----------------------------------------------------------------- geometry
    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) orthonormal vectors of the camera frame.

        When ``up`` is parallel to the viewing direction (e.g. an orbit at 90
        degrees elevation) it is replaced by +x, then +y, so that the view is
        always defined, and the same in both backends.
        """
        f = _unit(np.asarray(self.center, dtype=np.float64) - np.asarray(self.eye, np.float64))
        for cand in (self.up, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
            s = np.cross(f, np.asarray(cand, dtype=np.float64))
            if np.linalg.norm(s) > 1e-6:
                break
        s = _unit(s)
        u = np.cross(s, f)
        return s, u, f

    def focal_px(self, height: int) -> float:
        """Focal length in pixels for an image ``height`` pixels tall."""
        return (height / 2) / math.tan(math.radians(self.fov_deg) / 2)

    def depth(self, xyz: np.ndarray) -> np.ndarray:
        """Distance of each point along the viewing direction (negative = behind)."""
        _, _, f = self.basis()
        return (np.asarray(xyz, dtype=np.float64) - np.asarray(self.eye)) @ f

    def project(self, xyz: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Continuous pixel coordinates (N, 2) as (column, row) and depths (N,).

        Pixel (i, j) covers [i, i+1) x [j, j+1); row 0 is the top of the image.
        Points with depth <= 0 get NaN coordinates.
        """
        s, u, f = self.basis()
        d = np.asarray(xyz, dtype=np.float64).reshape(-1, 3) - np.asarray(self.eye)
        xc, yc, z = d @ s, d @ u, d @ f
        fp = self.focal_px(height)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = width / 2 + fp * xc / z
            row = height / 2 - fp * yc / z
        bad = z <= 0
        col[bad] = np.nan
        row[bad] = np.nan
        return np.stack([col, row], axis=1), z

    def clip_planes(self, xyz: np.ndarray) -> tuple[float, float]:
        """(near, far) that enclose ``xyz`` with some slack; shared by both backends."""
        z = self.depth(xyz) if len(xyz) else np.array([1.0])
        zf = float(np.max(z)) if len(z) else 1.0
        far = max(zf * 1.5, 1.0) + 1.0
        # a near plane far below the closest point costs depth precision, nothing else
        near = max(far * 1e-4, 0.05)
        return near, far
