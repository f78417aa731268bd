"""Rendered predictions: the paper's Fig. 1 / Fig. 5 pattern (GT | closed-set | open-set),
unknown points in pink, known classes slightly dimmed so the pink stands out."""

from __future__ import annotations

import colorsys
import math

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, UNKNOWN_RGB, Split, Taxonomy
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import (
    IGNORE_RGB,
    distinct_palette,
    highlight,
    label_colors,
    place_colors,
)
from real_mini.rendering.figures import legend_for, panels
from real_mini.rendering.renderer import render_points

#: muted colours for classes whose palette colour is close to the unknown pink (e.g.
#: SemanticKITTI's magenta road, pink bicyclist), so that pink always means "unknown".
LOOKALIKE_RGB = ((105, 105, 125), (150, 110, 70), (80, 130, 120), (150, 150, 90),
                 (120, 90, 150))
#: RGB distance below which a class colour counts as a look-alike of the unknown pink.
LOOKALIKE_DIST = 112.0
#: a saturated, bright colour within this many degrees of hue of the unknown pink also
#: counts as a look-alike, however far in RGB: the eye reads hue, and SemanticKITTI's light
#: pink parking (255, 150, 255; 169 from the pink in RGB, 28 degrees of hue) read as
#: "flagged unknown" next to it
LOOKALIKE_HUE = 30.0


def near_pink(rgb: np.ndarray) -> np.ndarray:
    """Which (N, 3) colours lie within :data:`LOOKALIKE_DIST` of the unknown pink in RGB."""
    c = np.asarray(rgb, np.float64).reshape(-1, 3)
    return np.linalg.norm(c - np.asarray(UNKNOWN_RGB), axis=1) < LOOKALIKE_DIST


def pink_lookalike(rgb: np.ndarray) -> np.ndarray:
    """Which (N, 3) colours a reader could take for the unknown pink: :func:`near_pink`, or
    of its hue (:data:`LOOKALIKE_HUE`), saturated (HLS saturation >= 0.5) and not dark
    (lightness >= 0.4)."""
    c = np.asarray(rgb, np.float64).reshape(-1, 3)
    pink_hue = colorsys.rgb_to_hls(*(np.asarray(UNKNOWN_RGB) / 255))[0] * 360

    def looks_pink(x: np.ndarray) -> bool:
        hue, light, sat = colorsys.rgb_to_hls(*(x / 255))
        gap = abs((hue * 360 - pink_hue + 180) % 360 - 180)
        return gap < LOOKALIKE_HUE and sat >= 0.5 and light >= 0.4

    return near_pink(c) | np.array([looks_pink(x) for x in c], dtype=bool)


def figure_palette(split: Split) -> np.ndarray:
    """The split's model palette with look-alikes of the unknown pink, and of each other,
    recoloured.

    In the SemanticKITTI palette road is magenta (255, 0, 255), next to the
    unknown's deep pink (255, 20, 147): even dimmed, students read it as unknown,
    so such classes take the first free colour of ``LOOKALIKE_RGB`` (muted), then
    of ``DISTINCT_RGB``. In the nuScenes palette trailer (255, 140, 0) is car
    (255, 158, 0) to the eye, so a trailer predicted as car looks like one
    predicted as trailer: a class whose colour lies within ``TWIN_DIST`` of a
    class placed before it takes the first free colour of ``DISTINCT_RGB``.
    "Free" means at least ``TWIN_DIST`` from every colour placed and no pink look-alike
    (:func:`pink_lookalike`: near it in RGB, or of its hue and bright). The classes that
    are not pink look-alikes are placed first (in model-id order, old before novel), the
    look-alikes last.
    """
    own = split.model_palette()
    pink = pink_lookalike(own)
    ids = [i for i in range(len(own)) if i != UNKNOWN]
    near = near_pink(own)
    # road (the largest class) is the first look-alike, so it keeps the slate grey; the
    # look-alikes by hue alone come last, so the colours of the others stay as they were
    order = [i for i in ids if not pink[i]] + sorted(
        (i for i in ids if pink[i]),
        key=lambda i: (split.model_classes[i] != "road", not near[i]))

    def options(i: int) -> list:
        return [own[i]] if not pink[i] else list(LOOKALIKE_RGB)

    return place_colors(own, order, options, refuse=lambda c: bool(pink_lookalike(c)[0]),
                        name=lambda i: split.model_classes[i])


def prediction_colors(labels: np.ndarray, split: Split, dim: float = 0.5) -> np.ndarray:
    """Colours of model-id labels for figures: :func:`figure_palette` per class, IGNORE
    grey, UNKNOWN pink; the old classes blended toward light grey by ``dim``.

    The novel classes keep their full colour, as the unknown pink does: an IL figure is
    about them (Fig. 7-8), and dimmed, the KITTI world's other-vehicle blue was the same
    lavender as truck, the class M_c takes it for.
    """
    labels = np.asarray(labels)
    rgb = label_colors(np.where(labels == IGNORE, -1, labels), figure_palette(split), IGNORE_RGB)
    out = highlight(rgb, labels == UNKNOWN, UNKNOWN_RGB, dim=dim)
    novel = labels > split.num_old  # model ids: 0 unknown, 1..C old, then the novel classes
    out[novel] = rgb[novel]
    return out


def focus_camera(xyz: np.ndarray, mask: np.ndarray, distance: float = 24.0,
                 elevation: float = 32.0) -> Camera:
    """Orbit camera on the masked object, on the sensor's side (or a chase view if none).

    An elongated object (a bus, a trailer: the horizontal spread of its points along one
    axis at least twice that across it) is seen across its long axis, from the side that
    faces the sensor, so it shows its length instead of its end.
    """
    if not mask.any():
        return Camera.chase()
    pts = xyz[mask]
    c = pts.mean(0)
    to_sensor = -c[:2] / max(float(np.linalg.norm(c[:2])), 1e-6)
    view = to_sensor
    if len(pts) >= 3:
        spread, axes = np.linalg.eigh(np.cov((pts[:, :2] - c[:2]).T))
        if spread[1] > 4.0 * spread[0]:  # variances: the std. deviations differ twofold
            across = np.array([-axes[1, 1], axes[0, 1]])
            view = across if across @ to_sensor >= 0 else -across
    azimuth = math.degrees(math.atan2(view[1], view[0]))
    return Camera.orbit(azimuth, elevation, distance, center=(float(c[0]), float(c[1]),
                                                              float(c[2])))


def object_callouts(xyz: np.ndarray, objects: dict[str, list[np.ndarray]], camera: Camera,
                    width: int, height: int, pad: float = 6.0) -> list:
    """Boxes around objects in a render: ``objects`` maps a text to point-index arrays (one
    per object); each visible object gets its projected bounding box (``pad`` pixels wider),
    the text on the largest object of each entry only. For ``panels(callouts=...)``."""
    boxes = []
    for text, groups in objects.items():
        placed = []
        for idx in groups:
            uv, depth = camera.project(xyz[idx], width, height)
            ok = (depth > 0) & np.isfinite(uv).all(1)
            if not ok.any():
                continue
            (c0, r0), (c1, r1) = uv[ok].min(0) - pad, uv[ok].max(0) + pad
            if c1 < 0 or r1 < 0 or c0 > width or r0 > height:
                continue
            placed.append((len(idx), (max(c0, 0.0), max(r0, 0.0), min(c1, width - 1.0),
                                      min(r1, height - 1.0))))
        placed.sort(key=lambda t: -t[0])
        boxes += [(text if k == 0 else "", box) for k, (_, box) in enumerate(placed)]
    return boxes


def prediction_panels(
    xyz: np.ndarray, label_sets: list[np.ndarray], titles: list[str], split: Split,
    camera: Camera | None = None, width: int = 960, height: int = 600, point_size: float = 3.0,
    callouts: list | None = None,
):
    """One rendered panel per label set (e.g. GT, closed-set, open-set) with a class legend;
    ``callouts`` as :func:`object_callouts` returns them, for the same camera and size."""
    cam = camera if camera is not None else focus_camera(xyz, label_sets[0] == UNKNOWN)
    images = [render_points(xyz, prediction_colors(lab, split), cam, width, height, point_size)
              for lab in label_sets]
    return panels(images, titles, legend=prediction_legend(label_sets, split),
                  callouts=callouts)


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
    palette = distinct_palette(taxonomy.palette_array())
    return legend_for([taxonomy.class_names[i - 1] for i in ids], palette[ids])
