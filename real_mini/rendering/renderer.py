"""Render coloured point clouds to RGB arrays, headless.

Two backends produce the same framing for the same :class:`Camera`:

* ``"open3d"``: Open3D's Filament ``OffscreenRenderer`` (Vulkan; llvmpipe on a
  CPU-only machine), unlit points, post-processing off so that class colours
  come out exactly and repeated frames are bit-identical.
* ``"fallback"``: a vectorised numpy z-buffer that splats square points.

Which one is used is decided once per process by :func:`backend`. Creating
the Open3D renderer without a working Vulkan driver aborts the whole process
(no Python exception), so the first call probes it in a child process. Set
``REAL_MINI_RENDERER=open3d`` or ``=fallback`` to skip the probe.

Open3D renders happen in one child process that owns the only Filament
renderer (:mod:`real_mini.rendering.server`), so :func:`render_points` is safe
from any thread (Filament aborts when a thread other than its creator uses
it) and memory stays bounded (its read-back leaks; the child is recycled).
If the child fails twice in a row, the process switches to the fallback with
one warning; :func:`fallback_reason` says why.

A renderer's size is fixed at creation (``Open3DScene.set_view_size`` does
not change the read-back size), so the child's canvas is the *first*
requested size of the process. A later request of another size is rendered on
that canvas with the requested aspect ratio in the projection and resampled
with nearest-neighbour (exact palette colours, same framing; point sizes are
scaled so splats keep their pixel size). For best quality, use one image size
per process, or make the first render at the largest size you need.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import warnings
from collections.abc import Sequence

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Taxonomy
from real_mini.errors import ConfigError, RenderError
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import IGNORE_RGB, distinct_palette, label_colors, score_colors
from real_mini.rendering.server import server

ENV_VAR = "REAL_MINI_RENDERER"
BACKENDS = ("open3d", "fallback")
COLOR_BY = ("label", "remission", "height", "range")

_PROBE_SCRIPT = """
import numpy as np
import open3d as o3d
from open3d.visualization import rendering
r = rendering.OffscreenRenderer(64, 64)
r.scene.view.set_post_processing(False)
pc = o3d.geometry.PointCloud()
pc.points = o3d.utility.Vector3dVector(np.zeros((1, 3)))
m = rendering.MaterialRecord()
m.shader = "defaultUnlit"
r.scene.add_geometry("p", pc, m)
r.setup_camera(60.0, [0, 0, 0], [0, 0, 5], [0, 1, 0], 0.1, 10.0)
img = np.asarray(r.render_to_image())
assert img.shape == (64, 64, 3), img.shape
print("REAL_MINI_PROBE_OK", flush=True)
"""

_lock = threading.RLock()
_backend: str | None = None
_warned = False
_reason: str | None = None  # why this process renders with the fallback


# --------------------------------------------------------------------- backend
def _probe_open3d(timeout: float = 120.0) -> tuple[bool, str]:
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT],
            capture_output=True, text=True, timeout=timeout,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"probe did not finish ({exc})"
    if proc.returncode == 0 and "REAL_MINI_PROBE_OK" in proc.stdout:
        return True, ""
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
    return False, f"probe exited with status {proc.returncode}: {tail[0][:200]}"


def _fall_back(reason: str) -> str:
    global _backend, _warned, _reason
    _backend, _reason = "fallback", reason
    if not _warned:
        _warned = True
        warnings.warn(
            f"Open3D offscreen rendering is not available ({reason}); using the numpy "
            f"fallback renderer. Install a Vulkan driver (e.g. Debian libvulkan1 and "
            f"mesa-vulkan-drivers) for Open3D, or set {ENV_VAR}=fallback to silence this.",
            RuntimeWarning, stacklevel=3,
        )
    return _backend


def backend() -> str:
    """``"open3d"`` or ``"fallback"``: the backend this process renders with.

    Decided once: ``$REAL_MINI_RENDERER`` if set, else a child-process probe
    of Open3D (a second or so). Warns once when it falls back.
    """
    global _backend
    with _lock:
        if _backend is not None:
            return _backend
        forced = os.environ.get(ENV_VAR, "").strip().lower()
        if forced:
            if forced not in BACKENDS:
                raise ConfigError(
                    f"{ENV_VAR}={forced!r} is not a renderer; use one of {', '.join(BACKENDS)}"
                )
            _backend = forced
            return _backend
        ok, reason = _probe_open3d()
        if ok:
            _backend = "open3d"
            return _backend
        return _fall_back(reason)


def fallback_reason() -> str | None:
    """Why this process renders with the numpy fallback (None while Open3D works)."""
    return _reason


def _render_open3d(xyz, rgb, camera, width, height, point_size, background) -> np.ndarray:
    return server().render(xyz, rgb, camera, width, height, point_size, background)


# --------------------------------------------------------------------- fallback
def _render_fallback(xyz, rgb, camera, width, height, point_size, background) -> np.ndarray:
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = np.asarray(background, dtype=np.uint8)
    if not len(xyz):
        return img
    uv, z = camera.project(xyz, width, height)
    near, far = camera.clip_planes(xyz)
    s = max(1, int(round(point_size)))
    with np.errstate(invalid="ignore"):
        # first pixel whose centre lies inside the splat [p - s/2, p + s/2)
        c0 = np.ceil(uv[:, 0] - s / 2 - 0.5)
        r0 = np.ceil(uv[:, 1] - s / 2 - 0.5)
        keep = (z > near) & (z < far) & (c0 > -s) & (c0 < width) & (r0 > -s) & (r0 < height)
    idx = np.nonzero(keep)[0]
    if not len(idx):
        return img
    idx = idx[np.argsort(z[idx], kind="stable")]  # nearest first
    c0 = c0[idx].astype(np.int64)
    r0 = r0[idx].astype(np.int64)
    m = len(idx)
    d = np.arange(s)
    cols = (c0[None, :] + np.tile(d, s)[:, None]).ravel()
    rows = (r0[None, :] + np.repeat(d, s)[:, None]).ravel()
    rank = np.tile(np.arange(m, dtype=np.int64), s * s)
    ok = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    # one sort of (pixel, depth rank) keys; the first key of each pixel is its nearest point
    key = np.sort((rows[ok] * width + cols[ok]) * m + rank[ok])
    pix, rnk = np.divmod(key, m)
    first = np.ones(len(key), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    img.reshape(-1, 3)[pix[first]] = rgb[idx[rnk[first]]]
    return img


# --------------------------------------------------------------------- public API
def render_points(
    xyz: np.ndarray,
    rgb_uint8: np.ndarray,
    camera: Camera,
    width: int = 1280,
    height: int = 720,
    point_size: float = 2.0,
    background: Sequence[int] = (255, 255, 255),
    backend_name: str | None = None,
) -> np.ndarray:
    """Render points (N, 3) with colours (N, 3) uint8; returns (height, width, 3) uint8.

    ``point_size`` is the splat edge in pixels. ``backend_name`` overrides
    :func:`backend` for this call (``"fallback"`` always works).
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3) if len(xyz) else np.zeros((0, 3))
    rgb = np.asarray(rgb_uint8)
    if rgb.shape != (len(xyz), 3):
        raise ValueError(f"rgb_uint8 must have shape ({len(xyz)}, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb_uint8 must be uint8 (0..255), got {rgb.dtype}")
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        xyz, rgb = xyz[finite], rgb[finite]
    name = backend_name or backend()
    if name not in BACKENDS:
        raise ConfigError(f"renderer {name!r} does not exist; use one of {', '.join(BACKENDS)}")
    if name == "open3d":
        args = (xyz, rgb, camera, width, height, point_size, background)
        try:
            return _render_open3d(*args)
        except RenderError:
            try:  # a fresh child once: one bad frame must not cost the session
                return _render_open3d(*args)
            except RenderError as exc:
                if backend_name:
                    raise
                _fall_back(f"Open3D rendering failed: {exc}")
    return _render_fallback(xyz, rgb, camera, width, height, point_size, background)


def scan_colors(
    scan: Scan, taxonomy: Taxonomy | None = None, color_by: str = "label"
) -> tuple[np.ndarray, dict | None]:
    """Per-point colours of a scan and, for scalar colourings, its colour bar.

    The colour bar is a dict (cmap, vmin, vmax, label) for :func:`panels`.
    Labels go raw id -> training id (``taxonomy.lut()``) -> the data set's palette with
    near-twin colours told apart (:func:`~real_mini.rendering.colors.distinct_palette`);
    raw ids outside the learning map are grey.
    """
    if color_by not in COLOR_BY:
        raise ConfigError(
            f"color_by={color_by!r} is not supported; use one of {', '.join(COLOR_BY)}"
        )
    if color_by == "label":
        if scan.semantic is None:
            raise ConfigError(
                f"scan {scan.name or '(unnamed)'} has no labels; use color_by='remission', "
                f"'height' or 'range'"
            )
        if taxonomy is None:
            raise ConfigError("color_by='label' needs the taxonomy of the scan's data set")
        lut = taxonomy.lut()
        raw = np.asarray(scan.semantic).astype(np.int64) & 0xFFFF
        tid = np.full(len(raw), -1, dtype=np.int64)
        inside = raw < len(lut)
        tid[inside] = lut[raw[inside]]
        return label_colors(tid, distinct_palette(taxonomy.palette_array()), IGNORE_RGB), None
    xyz = scan.xyz.astype(np.float64)
    if color_by == "remission":
        v = scan.remission.astype(np.float64)
        cmap, label = "viridis", "remission"
        lo, hi = 0.0, (np.percentile(v, 99) if len(v) else 1.0)
    elif color_by == "height":
        v = xyz[:, 2]
        cmap, label = "viridis", "height z [m]"
        lo, hi = np.percentile(v, [1, 99]) if len(v) else (0.0, 1.0)
    else:
        v = np.linalg.norm(xyz, axis=1)
        cmap, label = "plasma", "range [m]"
        lo, hi = 0.0, (np.percentile(v, 99) if len(v) else 1.0)
    lo, hi = float(lo), float(max(hi, lo + 1e-6))
    bar = {"cmap": cmap, "vmin": lo, "vmax": hi, "label": label}
    return score_colors(v, cmap, lo, hi), bar


def render_scan(
    scan: Scan,
    taxonomy: Taxonomy | None = None,
    color_by: str = "label",
    camera: Camera | None = None,
    width: int = 1280,
    height: int = 720,
    point_size: float = 2.0,
    background: Sequence[int] = (255, 255, 255),
    backend_name: str | None = None,
) -> np.ndarray:
    """Colour a :class:`Scan` (see :func:`scan_colors`) and render it.

    The default camera is :meth:`Camera.chase`: a third-person street view
    from behind and above the sensor.
    """
    rgb, _ = scan_colors(scan, taxonomy, color_by)
    cam = camera if camera is not None else Camera.chase()
    return render_points(scan.xyz, rgb, cam, width, height, point_size, background, backend_name)
