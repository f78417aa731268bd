"""Rendered predictions: the paper's Fig. 1 / Fig. 6 pattern (GT | closed-set | open-set),
unknown points in pink, known classes slightly dimmed so the pink stands out."""

from __future__ import annotations

import math

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, UNKNOWN_RGB, Split, Taxonomy
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import IGNORE_RGB, highlight, label_colors
from real_mini.rendering.figures import legend_for, panels
from real_mini.rendering.renderer import render_points

#: muted colours for classes whose palette colour is close to the unknown pink (e.g.
#: SemanticKITTI's magenta road, pink bicyclist), so that pink always means "unknown".
LOOKALIKE_RGB = ((105, 105, 125), (150, 110, 70), (80, 130, 120), (150, 150, 90),
                 (120, 90, 150))
#: RGB distance below which a class colour counts as a look-alike of the unknown pink.
LOOKALIKE_DIST = 112.0


def figure_palette(split: Split) -> np.ndarray:
    """The split's model palette with look-alikes of the unknown pink recoloured.

    In the SemanticKITTI palette road is magenta (255, 0, 255), next to the
    unknown's deep pink (255, 20, 147): even dimmed, students read it as unknown.
    """
    pal = split.model_palette().copy()
    dist = np.linalg.norm(pal.astype(np.int64) - np.asarray(UNKNOWN_RGB), axis=1)
    close = [i for i in np.flatnonzero(dist < LOOKALIKE_DIST) if i != UNKNOWN]
    # road (the largest class) gets the slate grey; the others the remaining colours
    close.sort(key=lambda i: split.model_classes[i] != "road")
    for k, i in enumerate(close):
        pal[i] = LOOKALIKE_RGB[k % len(LOOKALIKE_RGB)]
    return pal


def prediction_colors(labels: np.ndarray, split: Split, dim: float = 0.5) -> np.ndarray:
    """Colours of model-id labels for figures: :func:`figure_palette` per class, IGNORE
    grey, UNKNOWN pink; known classes blended toward light grey by ``dim``."""
    rgb = label_colors(np.where(labels == IGNORE, -1, labels), figure_palette(split), IGNORE_RGB)
    return highlight(rgb, labels == UNKNOWN, UNKNOWN_RGB, dim=dim)


def focus_camera(xyz: np.ndarray, mask: np.ndarray, distance: float = 24.0,
                 elevation: float = 32.0) -> Camera:
    """Orbit camera on the sensor's side of the masked object (or a chase view if none)."""
    if not mask.any():
        return Camera.chase()
    c = xyz[mask].mean(0)
    azimuth = math.degrees(math.atan2(-c[1], -c[0]))
    return Camera.orbit(azimuth, elevation, distance, center=(float(c[0]), float(c[1]),
                                                              float(c[2])))


def prediction_panels(
    xyz: np.ndarray, label_sets: list[np.ndarray], titles: list[str], split: Split,
    camera: Camera | None = None, width: int = 960, height: int = 600, point_size: float = 3.0,
):
    """One rendered panel per label set (e.g. GT, closed-set, open-set) with a class legend."""
    cam = camera if camera is not None else focus_camera(xyz, label_sets[0] == UNKNOWN)
    images = [render_points(xyz, prediction_colors(lab, split), cam, width, height, point_size)
              for lab in label_sets]
    return panels(images, titles, legend=prediction_legend(label_sets, split))


def prediction_legend(label_sets: list[np.ndarray], split: Split) -> list:
    """Legend entries (name, rgb) of the model ids present in ``label_sets``, as figures
    colour them (:func:`prediction_colors`)."""
    shown = [int(i) for i in np.unique(np.concatenate(label_sets)) if i != IGNORE]
    rows = np.stack([prediction_colors(np.array([i]), split)[0] for i in shown])
    return legend_for([split.model_classes[i] for i in shown], rows)


def class_legend(taxonomy: Taxonomy, scans: list[Scan]) -> list:
    """Legend entries (name, rgb) of the training classes present in ``scans``."""
    ids = np.unique(np.concatenate([taxonomy.lut()[s.semantic] for s in scans]))
    ids = [int(i) for i in ids if i > 0]
    return legend_for([taxonomy.class_names[i - 1] for i in ids], taxonomy.palette_array()[ids])
