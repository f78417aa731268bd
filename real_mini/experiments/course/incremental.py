"""Notebook 4, incremental learning: pseudo labels, the IL table, the unknown after IL."""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.figure import Figure
from torch.nn import functional as F

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import predict_scan
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.experiments.course.common import (
    RENDER_SIZE,
)
from real_mini.model.network import RealNet
from real_mini.rendering.views import (
    focus_camera,
    prediction_panels,
)
from real_mini.training.synthesis import synthesize_unknowns


def closed_predictions_figure(models: dict[str, RealNet], scan: Scan, split: Split,
                              step: int) -> Figure:
    """Ground truth (``step`` novel classes known) | each model's closed-set prediction (Eq. 14)."""
    gt = model_labels(scan, split, "eval", step=step)
    preds = [predict_scan(m, scan, "closed", split.num_old)["pred"] for m in models.values()]
    cam = focus_camera(scan.xyz, model_labels(scan, split, "eval") == UNKNOWN, distance=30.0)
    return prediction_panels(scan.xyz, [gt, *preds], ["ground truth",
                             *[f"{name} prediction" for name in models]], split, camera=cam,
                             **RENDER_SIZE)


def pseudo_label_figure(teacher: RealNet, scan: Scan, split: Split, step: int = 1,
                        threshold: float | None = None, unknown_threshold: float | None = None
                        ) -> tuple[Figure, dict]:
    """Eq. 12-13 on one scan: GT of the new class only | pseudo labels of M_o | merged.

    ``unknown_threshold`` is M_o's λ_th: points it flags unknown get no pseudo
    label (the unknown filter of training, off by default). Returns the figure
    and, per panel, the share of the scan's points that carry a label.
    """
    from real_mini.training.incremental import pseudo_labels

    known = teacher.config.num_promoted
    given = model_labels(scan, split, "incremental", step=step, known=known)
    nothing = np.full(len(scan), IGNORE, dtype=np.int64)
    pseudo = pseudo_labels(teacher, scan, split, step, known, threshold, given=nothing,
                           unknown_threshold=unknown_threshold)
    merged = pseudo_labels(teacher, scan, split, step, known, threshold,
                           unknown_threshold=unknown_threshold)
    cam = focus_camera(scan.xyz, given != IGNORE, distance=30.0)
    fig = prediction_panels(scan.xyz, [given, pseudo, merged],
                            ["given: labels of the new class only (Y_nv)",
                             "pseudo labels from M_o (pY_old, Eq. 13)",
                             "merged Y_nm = pY_old ∪ Y_nv (Eq. 12)"], split, camera=cam,
                            **RENDER_SIZE)
    shares = {k: round(float((v != IGNORE).mean()), 3)
              for k, v in (("given", given), ("pseudo", pseudo), ("merged", merged))}
    return fig, shares


def il_table(models: dict[str, RealNet], data: LidarDataset, split: Split, step: int
             ) -> dict[str, dict]:
    """mIoU / mIoU_novel / mIoU_old (Eq. 14, Tab. 3) of each model, rounded to 0.1."""
    from real_mini.evaluation.evaluate import il_metrics

    out = {}
    for name, model in models.items():
        m = il_metrics(model, data, split, step)
        out[name] = {k: round(float(m[k]), 1) for k in ("miou", "miou_novel", "miou_old")}
    return out


def pseudo_label_sweep(teacher: RealNet, data: LidarDataset, split: Split,
                       thresholds: list[float | None], step: int = 1,
                       unknown_threshold: float | None = None) -> dict:
    """Coverage and accuracy of the merged labels (Eq. 12) per confidence threshold.

    Coverage: share of labelled points that get a training label; accuracy: how
    often that label is right (the new class's GT is always right). No training.
    ``unknown_threshold``: M_o's λ_th for the unknown filter (None, the training
    default: no filter).
    """
    from real_mini.training.incremental import pseudo_labels
    from real_mini.training.teacher import pseudo_label_quality

    scans = [data[i] for i in range(len(data))]
    known = teacher.config.num_promoted
    return {th: pseudo_label_quality(scans, [pseudo_labels(teacher, s, split, step, known, th,
                                                           unknown_threshold=unknown_threshold)
                                             for s in scans], split, step)
            for th in thresholds}


def unknown_filter_report(teacher: RealNet, data: LidarDataset, split: Split,
                          unknown_threshold: float, step: int = 1) -> dict:
    """What the unknown filter (Eq. 10 at M_o's λ_th) would take out of the pseudo labels.

    ``removed``: share of the pseudo-labelled points that lose their label;
    ``later_novel``: share of those that belong to a novel class still unknown
    after the step (the points the filter is meant to catch; the rest were
    known-class points); ``per_class``: per ground-truth class, the share of
    its points that lose the label (classes with a pseudo label only).
    """
    from real_mini.training.incremental import pseudo_labels

    names = split.model_classes
    known = teacher.config.num_promoted
    lost = np.zeros(len(names), np.int64)
    had = np.zeros(len(names), np.int64)
    for i in range(len(data)):
        scan = data[i]
        truth = model_labels(scan, split, "eval", step=step)  # later novel classes: UNKNOWN
        plain = pseudo_labels(teacher, scan, split, step, known)
        filtered = pseudo_labels(teacher, scan, split, step, known,
                                 unknown_threshold=unknown_threshold)
        given = model_labels(scan, split, "incremental", step=step, known=known) != IGNORE
        pseudo = (plain != IGNORE) & ~given & (truth != IGNORE)
        gone = pseudo & (filtered == IGNORE)
        np.add.at(had, truth[pseudo], 1)
        np.add.at(lost, truth[gone], 1)
    total = max(int(had.sum()), 1)
    return {"removed": round(float(lost.sum() / total), 4),
            "later_novel": round(float(lost[UNKNOWN] / max(lost.sum(), 1)), 4),
            "per_class": {names[c]: round(float(lost[c] / had[c]), 3)
                          for c in np.argsort(-lost) if had[c] and c != UNKNOWN}}


@torch.no_grad()
def synthetic_unknown_auroc(models: dict[str, RealNet], data: LidarDataset, split: Split,
                            step: int, seed: int = 0) -> dict[str, float]:
    """AUROC (%) of each model's unknown probability on objects none of its classes describe.

    Every K_syn instance (cars) of the scans is rescaled into an unknown object
    (Sec. 4.2, p_syn = 1, seeded); the unknown column of Eq. 2 should rank its
    points above those of the known classes.
    """
    out: dict[str, list] = {name: [[], []] for name in models}
    for i in range(len(data)):
        scan = data[i]
        labels = model_labels(scan, split, "eval", step=step)
        res = synthesize_unknowns(scan.points, labels, scan.instance,
                                  split.model_ids(split.k_syn), np.random.default_rng([seed, i]),
                                  p_syn=1.0)
        keep = res.labels != IGNORE
        for name, model in models.items():
            prob = F.softmax(model.logits_open(model.forward_scan(res.points)[0]), 1)[:, UNKNOWN]
            out[name][0].append(res.mask[keep])
            out[name][1].append(prob.numpy()[keep])
    return {name: round(100 * open_set_metrics(np.concatenate(t), np.concatenate(s))["auroc"], 1)
            for name, (t, s) in out.items()}
