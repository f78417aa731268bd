"""Notebook 4, unknown-object synthesis (Sec. 4.2): what resizing a car does to a scan."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from real_mini.data.dataset import model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import Split
from real_mini.experiments.course.common import RENDER_SIZE
from real_mini.rendering.figures import panels
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import focus_camera, prediction_colors, prediction_legend
from real_mini.training.synthesis import Synthesis, resize_objects, synthesize_unknowns


def synthesize(scan: Scan, split: Split, seed: int = 0, **kwargs) -> Synthesis:
    """:func:`~real_mini.training.synthesis.synthesize_unknowns` on a scan's training labels
    (K_syn of ``split``), as one training step draws it; ``kwargs``: p_syn, mode, shrink, grow."""
    labels = model_labels(scan, split, "closed")
    return synthesize_unknowns(scan.points, labels, scan.instance, split.model_ids(split.k_syn),
                               np.random.default_rng(seed), **kwargs)


def synthesis_figure(scan: Scan, split: Split, seed: int = 0, p_syn: float = 1.0,
                     mode: str = "plain") -> tuple[Figure, np.ndarray]:
    """Fig. 4 pattern: a scan before / after unknown-object synthesis, pink = unknown.

    Returns the figure and the scale factor of every synthesized object.
    """
    labels = model_labels(scan, split, "closed")
    res = synthesize(scan, split, seed, p_syn=p_syn, mode=mode)
    cam = focus_camera(scan.xyz, res.mask, distance=30.0)
    images = [render_points(scan.xyz, prediction_colors(labels, split), cam, point_size=3.0,
                            **RENDER_SIZE),
              render_points(res.points[:, :3], prediction_colors(res.labels, split), cam,
                            point_size=3.0, **RENDER_SIZE)]
    legend = prediction_legend([labels, res.labels], split)
    name = split.k_syn[0] if len(split.k_syn) == 1 else "K_syn object"
    fig = panels(images, ["before: training labels (novel class void = light grey)",
                          f"after: {res.scales.size} {name}(s) resized -> unknown (pink)"],
                 legend=legend)
    return fig, res.scales


def beam_rows(xyz: np.ndarray, geometry: dict) -> np.ndarray:
    """Range-image row of each point (the beam that would have hit it), as the model projects."""
    rng = np.linalg.norm(xyz, axis=1).clip(min=1e-3)
    pitch = np.arcsin(np.clip(xyz[:, 2] / rng, -1, 1))
    up, down = math.radians(geometry["fov_up"]), math.radians(geometry["fov_down"])
    rows = np.floor((up - pitch) / (up - down) * geometry["height"])
    return rows.clip(0, geometry["height"] - 1).astype(np.int64)


def object_report(scan: Scan, res: Synthesis, geometry: dict) -> list[dict]:
    """Per resized object: its factor, range, height, ground contact and ring spacing,
    before and after.

    ``ground shift`` is how far its lowest point moved (< 0: sunk into the ground,
    > 0: floating). ``ring spacing`` is its height over the beams that hit it: a
    real object at that range shows the "before" spacing, whatever its size.
    """
    rows = []
    for inst, s in zip(res.instances, res.scales, strict=True):
        m = scan.instance == inst
        before, after = scan.xyz[m], res.points[m, :3]
        beams = np.unique(beam_rows(before, geometry)).size
        h0 = float(np.ptp(before[:, 2]))
        h1 = float(np.ptp(after[:, 2]))
        rows.append({"instance": int(inst), "scale": float(s), "points": int(m.sum()),
                     "range_m": float(np.linalg.norm(before[:, :2].mean(0))),
                     "height_before_m": h0, "height_after_m": h1,
                     "ground_shift_m": float(after[:, 2].min() - before[:, 2].min()),
                     "beams": beams,
                     "ring_spacing_before_m": h0 / max(beams - 1, 1),
                     "ring_spacing_after_m": h1 / max(beams - 1, 1)})
    return rows


def closeup_object(scan: Scan, split: Split, range_m: tuple[float, float] = (6.0, 25.0)) -> int:
    """Instance id of the K_syn object with the most points whose centre lies ``range_m``
    from the sensor: well sampled, and far enough for a camera to see it whole."""
    labels = model_labels(scan, split, "closed")
    keep = np.isin(labels, split.model_ids(split.k_syn)) & (scan.instance > 0)
    best, best_n = None, 0
    for inst in np.unique(scan.instance[keep]):
        m = scan.instance == inst
        r = float(np.linalg.norm(scan.xyz[m, :2].mean(0)))
        if range_m[0] <= r <= range_m[1] and m.sum() > best_n:
            best, best_n = int(inst), int(m.sum())
    if best is None:
        raise ValueError(f"scan {scan.name!r} holds no {' / '.join(split.k_syn)} object "
                         f"{range_m[0]:g}-{range_m[1]:g} m away; pick another scan")
    return best


def closeup_figure(scan: Scan, split: Split, instance: int,
                   factors: tuple[float, ...] = (0.4, 2.5)) -> Figure:
    """Side views of one object: as scanned, then resized by each factor, plain (the paper)
    and ground-aware. One row per factor; unknown = pink."""
    labels = model_labels(scan, split, "closed")
    m = scan.instance == instance
    idx = np.flatnonzero(m)
    new_labels = labels.copy()
    new_labels[idx] = 0
    images, titles = [], []
    for s in factors:
        cam = focus_camera(scan.xyz, m, distance=4.0 + 3.5 * s, elevation=10.0)
        images.append(render_points(scan.xyz, prediction_colors(labels, split), cam,
                                    point_size=4.0, **RENDER_SIZE))
        titles.append(f"as scanned ({split.model_classes[int(labels[idx[0]])]})")
        for mode in ("plain", "ground"):
            pts = resize_objects(scan.points, idx, np.zeros(len(idx), np.int64),
                                 np.array([s]), mode)
            images.append(render_points(pts[:, :3], prediction_colors(new_labels, split), cam,
                                        point_size=4.0, **RENDER_SIZE))
            titles.append(f"x{s:g}, {'plain (paper)' if mode == 'plain' else 'ground-aware'}")
    return panels(images, titles, legend=prediction_legend([labels, new_labels], split),
                  ncols=3, panel_width=4.5)
