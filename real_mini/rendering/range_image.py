"""The range image a range-image network sees (RangeNet++ style), drawn as a picture.

The backbone never sees points: :func:`real_mini.model.projection.project` puts each
point in a pixel of an H x W image (row from its elevation angle, i.e. its beam;
column from its azimuth), and the network convolves that image. Here each pixel
shows its *nearest* point, as range-image figures usually do; the model itself
averages the points of a pixel.
"""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Taxonomy
from real_mini.model.projection import project
from real_mini.rendering.renderer import scan_colors

#: what a pixel can show: the scan colourings of :func:`~real_mini.rendering.scan_colors`
CHANNELS = ("label", "range", "remission", "height")
EMPTY_RGB = (255, 255, 255)


def pixels(xyz: np.ndarray, geometry: dict, width: int | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, col, range) of every point in the model's range image (``width`` overrides the
    geometry's, e.g. to see what a finer image would resolve)."""
    w = int(width or geometry["width"])
    row, col, rng = project(torch.from_numpy(np.ascontiguousarray(xyz, np.float32)),
                            geometry["height"], w, geometry["fov_up"], geometry["fov_down"])
    return row.numpy(), col.numpy(), rng.numpy()


def range_image(xyz: np.ndarray, rgb: np.ndarray, geometry: dict, width: int | None = None
                ) -> np.ndarray:
    """(H, W, 3) uint8: each pixel the colour of its nearest point, empty pixels white."""
    row, col, rng = pixels(xyz, geometry, width)
    h, w = geometry["height"], int(width or geometry["width"])
    image = np.empty((h, w, 3), np.uint8)
    image[:] = EMPTY_RGB
    far_first = np.argsort(-rng, kind="stable")  # the nearest point is written last
    image[row[far_first], col[far_first]] = rgb[far_first]
    return image


def pixel_stats(xyz: np.ndarray, geometry: dict, width: int | None = None) -> dict:
    """How the points share the pixels: image size, occupied share, points per occupied
    pixel (mean and max), and the share of points that are not their pixel's nearest."""
    row, col, _ = pixels(xyz, geometry, width)
    h, w = geometry["height"], int(width or geometry["width"])
    counts = np.bincount(row * w + col, minlength=h * w)
    occupied = counts > 0
    return {"height": h, "width": w, "points": int(len(xyz)),
            "occupied_share": float(occupied.mean()),
            "points_per_pixel": float(counts[occupied].mean()) if occupied.any() else 0.0,
            "max_points_per_pixel": int(counts.max(initial=0)),
            "hidden_share": float(1 - occupied.sum() / max(len(xyz), 1))}


def range_image_figure(scan: Scan, taxonomy: Taxonomy, geometry: dict,
                       channels: tuple[str, ...] = ("label", "range", "remission"),
                       width: int | None = None, crop: tuple[float, float] | None = None
                       ) -> Figure:
    """One row per channel, the full 360° (``crop``: a column window in [0, 1], e.g.
    (0.4, 0.6) = the 72° ahead of the sensor). Rows are beams, top = highest beam."""
    images = []
    for ch in channels:
        rgb, bar = scan_colors(scan, taxonomy, ch)
        images.append((ch, range_image(scan.xyz, rgb, geometry, width), bar))
    w = images[0][1].shape[1]
    lo, hi = (0, w) if crop is None else (int(crop[0] * w), int(crop[1] * w))
    h = geometry["height"]
    aspect = h / max(hi - lo, 1)
    fig_w = 12.0
    fig = Figure(figsize=(fig_w, len(images) * (fig_w * aspect + 0.45) + 0.2), dpi=100,
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(images), 1, squeeze=False)[:, 0]
    for ax, (ch, im, bar) in zip(axes, images, strict=True):
        ax.imshow(im[:, lo:hi], interpolation="nearest", aspect="auto")
        name = "class" if ch == "label" else bar["label"]
        ax.set_title(f"{name}: {h} beams x {w} columns"
                     + ("" if crop is None else f" (columns {lo}-{hi})"), fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([0, h - 1], ["top beam", "bottom beam"], fontsize=8)
    return fig
