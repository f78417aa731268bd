"""Headless rendering of point clouds: cameras, colours, Open3D/numpy renderers, figures."""

from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import (
    DIM_RGB,
    IGNORE_RGB,
    highlight,
    label_colors,
    score_colors,
)
from real_mini.rendering.figures import legend_for, panels, save_png
from real_mini.rendering.renderer import (
    backend,
    render_points,
    render_scan,
    scan_colors,
)

__all__ = [
    "Camera",
    "DIM_RGB",
    "IGNORE_RGB",
    "backend",
    "highlight",
    "label_colors",
    "legend_for",
    "panels",
    "render_points",
    "render_scan",
    "save_png",
    "scan_colors",
    "score_colors",
]
