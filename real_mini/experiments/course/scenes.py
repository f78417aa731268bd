"""Notebook 1, LiDAR scenes: summaries and renders of scans."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Taxonomy
from real_mini.experiments.course.common import (
    RENDER_SIZE,
)
from real_mini.rendering.camera import Camera
from real_mini.rendering.figures import panels
from real_mini.rendering.renderer import render_points, scan_colors
from real_mini.rendering.views import (
    class_legend,
)


def scan_summary(scan: Scan, taxonomy: Taxonomy) -> dict:
    """Points, beams, range and remission of a scan, and its five largest classes."""
    xyz, rem = scan.xyz, scan.remission
    out = {"points": len(scan), "beams": None if scan.ring is None else int(scan.ring.max()) + 1,
           "range_m": (round(float(np.linalg.norm(xyz, axis=1).min()), 1),
                       round(float(np.linalg.norm(xyz, axis=1).max()), 1)),
           "remission": (round(float(rem.min()), 2), round(float(rem.max()), 2))}
    if scan.semantic is not None:
        tid = taxonomy.lut()[scan.semantic]
        counts = np.bincount(np.clip(tid, 0, None), minlength=taxonomy.num_classes + 1)[1:]
        top = np.argsort(-counts, kind="stable")[:5]
        out["top_classes"] = {taxonomy.class_names[i]: round(float(counts[i] / len(scan)), 3)
                              for i in top if counts[i]}
    return out


def render_views(scan: Scan, taxonomy: Taxonomy, cameras: dict[str, Camera],
                 color_by: str = "label", point_size: float = 2.0) -> Figure:
    """One panel per named camera, with the class legend (or the colour bar)."""
    rgb, bar = scan_colors(scan, taxonomy, color_by)
    images = [render_points(scan.xyz, rgb, cam, point_size=point_size, **RENDER_SIZE)
              for cam in cameras.values()]
    legend = class_legend(taxonomy, [scan]) if color_by == "label" else None
    return panels(images, list(cameras), legend=legend, colorbar=bar)


def side_by_side(scans: list[Scan], titles: list[str], taxonomy: Taxonomy,
                 camera: Camera | None = None) -> Figure:
    """Several scans through one camera and one palette (e.g. synthetic vs real)."""
    cam = camera or Camera.chase()
    images = [render_points(s.xyz, scan_colors(s, taxonomy)[0], cam, point_size=2.0,
                            **RENDER_SIZE) for s in scans]
    return panels(images, titles, legend=class_legend(taxonomy, scans))
