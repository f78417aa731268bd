"""Notebook 2, the closed-set failure: what M_c calls the novel objects, and the baseline scores."""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.figure import Figure

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import UNKNOWN, Split
from real_mini.evaluation.evaluate import collect_methods, pick_model_threshold, predict_scan
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.experiments.course.common import (
    RENDER_SIZE,
)
from real_mini.model.network import RealNet
from real_mini.rendering.colors import score_colors
from real_mini.rendering.figures import panels
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import (
    focus_camera,
    prediction_colors,
    prediction_legend,
)


def failure_figure(model: RealNet, scan: Scan, split: Split) -> Figure:
    """Fig. 1 pattern: ground truth (novel in pink) | closed-set prediction | its confidence."""
    gt = model_labels(scan, split, "eval")
    r = predict_scan(model, scan, "msp", split.num_old)
    cam = focus_camera(scan.xyz, gt == UNKNOWN)
    conf = 1.0 - r["score"]
    images = [render_points(scan.xyz, prediction_colors(gt, split), cam, point_size=3.0,
                            **RENDER_SIZE),
              render_points(scan.xyz, prediction_colors(r["pred"], split), cam, point_size=3.0,
                            **RENDER_SIZE),
              render_points(scan.xyz, score_colors(conf, "viridis", 0.0, 1.0), cam,
                            point_size=3.0, **RENDER_SIZE)]
    legend = prediction_legend([gt, r["pred"]], split)
    bar = {"cmap": "viridis", "vmin": 0.0, "vmax": 1.0,
           "label": "confidence = max softmax probability (right panel)"}
    return panels(images, ["ground truth (novel other-vehicle = pink)",
                           "closed-set M_c prediction", "M_c confidence"],
                  legend=legend, colorbar=bar)


def novel_confusion(model: RealNet, data: LidarDataset, split: Split, top: int = 5) -> list:
    """Which old classes take the novel points: (class, share of novel points, mean confidence)."""
    preds, confs = [], []
    for i in range(len(data)):
        scan = data[i]
        novel = model_labels(scan, split, "eval") == UNKNOWN
        r = predict_scan(model, scan, "msp", split.num_old)
        preds.append(r["pred"][novel])
        confs.append(1.0 - r["score"][novel])
    pred, conf = np.concatenate(preds), np.concatenate(confs)
    ids, counts = np.unique(pred, return_counts=True)
    order = np.argsort(-counts, kind="stable")[:top]
    return [(split.model_classes[int(ids[k])], round(float(counts[k] / len(pred)), 3),
             round(float(conf[pred == ids[k]].mean()), 3)) for k in order]


def method_scores(models: dict[str, RealNet], data: LidarDataset, split: Split,
                  ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per method (``msp``, ``maxlogit``, ``mcdropout``, ``real``...): (is_unknown, score)."""
    torch.manual_seed(0)  # MC-Dropout draws dropout masks
    out = {}
    for model in {id(m): m for m in models.values()}.values():  # one pass per model
        methods = [name for name, m in models.items() if m is model]
        for method, c in collect_methods(model, data, split, methods, desc="scores").items():
            out[method] = (c.target == UNKNOWN, c.score)
    return {method: out[method] for method in models}


def score_table(scores: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, dict]:
    """AUROC / AUPR / FPR95 (in %, rounded to 0.1) of each method's unknown score."""
    return {m: {k: round(100 * v, 1) for k, v in open_set_metrics(*s).items()}
            for m, s in scores.items()}


def val_threshold(model: RealNet, val: LidarDataset, split: Split, method: str = "real"
                  ) -> float:
    """λ_th of Eq. 10 picked on the validation split (best F1 of the unknown), never on test;
    after IL only the classes the model has not learned count as unknown."""
    return round(pick_model_threshold(model, val, split, method=method), 3)


def confidence_gap(scores: dict[str, tuple[np.ndarray, np.ndarray]], method: str = "msp"
                   ) -> dict[str, float]:
    """Mean MSP confidence (1 - score) of old-class points vs novel points."""
    is_unknown, s = scores[method]
    return {"old points": round(float(1 - s[~is_unknown].mean()), 3),
            "novel points": round(float(1 - s[is_unknown].mean()), 3)}
