"""Notebook 5, the open-world loop: discovered objects, the loop, its strip and plot."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from real_mini.data.dataset import model_labels, novel_objects
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import predict_scan
from real_mini.experiments.course.common import RENDER_SIZE
from real_mini.model.network import RealNet
from real_mini.rendering.figures import panels
from real_mini.rendering.plots import discoveries_birdseye
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import (
    focus_camera,
    object_callouts,
    prediction_colors,
    prediction_legend,
)


def object_table(scan: Scan, objects: list, split: Split) -> list[dict]:
    """One row per discovered object: points, box size / centroid, mean score, majority GT class."""
    truth = model_labels(scan, split, "eval", step=len(split.novel))
    rows = []
    for k, obj in enumerate(objects):
        lab = truth[obj.indices]
        lab = lab[lab != IGNORE]
        major = int(np.bincount(lab).argmax()) if lab.size else IGNORE
        rows.append({"id": k, "points": len(obj.indices),
                     "size_m": tuple(round(float(v), 1) for v in obj.size),
                     "centroid_m": tuple(round(float(v), 1) for v in obj.centroid),
                     "mean_score": round(obj.score, 3),
                     "gt_class": split.model_classes[major] if major != IGNORE else "void",
                     "gt_share": round(float((lab == major).mean()), 2) if lab.size else 0.0})
    return rows


def box_edges(box_min: np.ndarray, box_max: np.ndarray, per_edge: int = 60) -> np.ndarray:
    """Points along the 12 edges of an axis-aligned box (to render it as a point cloud)."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    t = np.linspace(0.0, 1.0, per_edge)[:, None]
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.abs(corners[a] - corners[b]).sum() == 1]
    unit = np.concatenate([corners[a] + t * (corners[b] - corners[a]) for a, b in edges])
    return box_min + unit * (box_max - box_min)


def discovery_figure(scan: Scan, objects: list, open_pred: np.ndarray, split: Split,
                     step: int) -> Figure:
    """The discovered objects: rendered with their boxes (black edges), and from above.

    Left: ground truth (novel pink); middle: M_o's open-set prediction (Eq. 10);
    right: bird's-eye view with every box, green when the annotator labels it
    as the class of this ``step``, orange when it is something else.
    """
    gt = model_labels(scan, split, "eval")
    edges = np.concatenate([box_edges(o.box_min, o.box_max) for o in objects]) if objects \
        else np.zeros((0, 3))
    xyz = np.concatenate([scan.xyz, edges])
    black = np.zeros((len(edges), 3), np.uint8)
    inside = np.zeros(len(scan), bool)
    for o in objects:
        inside[o.indices] = True
    cam = focus_camera(scan.xyz, inside if inside.any() else gt == UNKNOWN, distance=40.0,
                       elevation=55.0)
    images = [render_points(xyz, np.concatenate([prediction_colors(lab, split), black]), cam,
                            point_size=3.0, **RENDER_SIZE) for lab in (gt, open_pred)]
    legend = prediction_legend([gt, open_pred], split)
    fig = panels([*images, np.full_like(images[0], 255)],
                 ["ground truth (novel = pink) + discovered boxes",
                  "open-set M_o (unknown = pink) + discovered boxes",
                  "bird's-eye view: green = labelled by the annotator"], legend=legend)
    ax = fig.axes[2]
    ax.clear()
    new = model_labels(scan, split, "incremental", step=step)
    discoveries_birdseye(ax, scan.xyz, open_pred == UNKNOWN, objects,
                         [(new[o.indices] != IGNORE).mean() >= 0.5 for o in objects])
    ax.set_title("bird's-eye view (pink: flagged points); box green = labelled by the\n"
                 "annotator this step, orange = not", fontsize=9)
    box = ax.get_position()  # leave room for the tick labels above the legend
    ax.set_position([box.x0 + 0.1 * box.width, box.y0 + 0.12 * box.height,
                     0.85 * box.width, 0.85 * box.height])
    return fig


def discover_scan(model: RealNet, scan: Scan, split: Split, threshold: float, step: int,
                  eps: float = 0.8, min_points: int = 15) -> tuple[dict, list, np.ndarray]:
    """One scan through the loop: prediction, discovered objects, the annotator's labels."""
    from real_mini.evaluation.discovery import discover_unknowns, simulate_annotator

    r = predict_scan(model, scan, "real", split.num_old)
    objects = discover_unknowns(scan.xyz, r["score"] >= threshold, r["score"], eps, min_points)
    return r, objects, simulate_annotator(scan, objects, split, step)


def loop_strip(scan: Scan, split: Split, m_c: RealNet, m_o: RealNet, steps: list[dict],
               thresholds: list[float]) -> Figure:
    """Paper Fig. 8: GT | closed-set M_c | open-set M_o | after each IL step, unknown pink.

    ``thresholds``: λ_th of Eq. 10 for M_o and for each step's model, in that order.
    """
    from real_mini.evaluation.evaluate import predict_open

    gt = model_labels(scan, split, "eval", step=len(split.novel))
    labels = [gt, predict_scan(m_c, scan, "msp", split.num_old)["pred"]]
    titles = ["ground truth (all classes)", "closed-set M_c", "open-set M_o (unknown pink)"]
    for model, th in zip([m_o] + [s["model"] for s in steps], thresholds, strict=True):
        r = predict_scan(model, scan, "real", split.num_old)
        labels.append(predict_open(r["pred"], r["score"], th))
    titles += [f"step {s['step']}: + {s['class']}" for s in steps]
    cam = focus_camera(scan.xyz, model_labels(scan, split, "eval") == UNKNOWN, distance=28.0,
                       elevation=40.0)
    images = [render_points(scan.xyz, prediction_colors(lab, split), cam, point_size=3.0,
                            **RENDER_SIZE) for lab in labels]
    legend = prediction_legend(labels, split)
    # a box around every novel object in view: a cone or a barrier is a few pixels wide
    callouts = object_callouts(scan.xyz, novel_objects(scan, split), cam, RENDER_SIZE["width"],
                               RENDER_SIZE["height"])
    return panels(images, titles, legend=legend, ncols=min(4, len(images)), panel_width=5.0,
                  callouts=callouts)


def loop_plot(closed_row: dict, runs: dict[str, list[dict]], split: Split) -> Figure:
    """mIoU_old and mIoU_novel (test) after each step, one line style per labelling regime."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(6.0, 3.8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for (name, rounds), style in zip(runs.items(), ("-", "--"), strict=False):
        x = list(range(len(rounds) + 1))
        for key, marker, color in (("miou_old", "o", "tab:blue"),
                                   ("miou_novel", "s", "tab:red")):
            ax.plot(x, [closed_row[key]] + [r["test"][key] for r in rounds], ls=style,
                    marker=marker, color=color, label=f"{key}, {name}")
    ticks = ["M_c"] + [f"+{split.novel[k]}" for k in range(max(len(r) for r in runs.values()))]
    ax.set_xticks(range(len(ticks)), ticks, rotation=15, fontsize=8)
    ax.set_ylabel("% on the test split")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"the open-world loop, {split.taxonomy.name} world")
    fig.tight_layout()
    return fig
