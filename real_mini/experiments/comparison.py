"""The paper's Fig. 5 on our worlds: one test scan through the closed-set model M_c and the
open-set model M_o, MSP's and REAL's open-set predictions (Eq. 10) side by side, and the
same scan with each score's top-ranked points (no λ_th at all)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels, novel_objects
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import Collected, collect_methods, predict_open, predict_scan
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.rendering.figures import panels, save_png
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import (
    focus_camera,
    object_callouts,
    prediction_colors,
    prediction_panels,
)

#: Fig. 5 sets MSP and REAL to the same recall on the scan it shows: each at the λ_th that
#: flags this share of the scan's novel points, so the panels differ only in what else a
#: method flags, the trade AUROC sums up. A λ_th picked on val does not keep its recall on
#: one scan (docs/decisions.md, "Fig. 5's scan and operating point").
FIG5_TPR = 0.5


def scan_thresholds(scores: dict[str, np.ndarray], novel: np.ndarray,
                    recall: float = FIG5_TPR) -> dict[str, float]:
    """λ_th of each score that flags (score >= λ_th, Eq. 10) at least ``recall`` of the
    ``novel`` points: its k-th highest score among them, k = ceil(recall x their number)
    (tied scores flag together, so a saturated score may flag more)."""
    if not novel.any():
        raise ValueError("the scan holds no novel point: no recall to set")
    k = max(1, math.ceil(recall * int(novel.sum())))
    return {m: float(np.sort(s[novel])[::-1][k - 1]) for m, s in scores.items()}


def typical_scan(m_c, m_o, data: LidarDataset, split: Split, device: str = "cpu") -> int:
    """Index of the scan Fig. 5 shows (:func:`typical_scan_of`), scoring ``data`` with MSP
    of M_c and REAL of M_o."""
    msp = collect_methods(m_c, data, split, ["msp"], device, desc="typical scan, MSP")["msp"]
    real = collect_methods(m_o, data, split, ["real"], device, desc="typical scan, REAL")["real"]
    return typical_scan_of(msp, real)


def typical_scan_of(msp: Collected, real: Collected) -> int:
    """Index of the scan Fig. 5 shows: the one whose AUROC of MSP (of M_c) and of REAL (of
    M_o) are together nearest to their AUROC over all the scans (the sum of both
    distances), among the scans with at least the median number of novel points of those
    that hold any, so the object is large enough to see. ``msp`` and ``real`` are the
    collected scores of the same scans, with their boundaries.

    Both scores count alike, so the rule favours neither, and the figure shows what Tab. 1
    says rather than one method's best or worst scan. (The scan with most novel points
    holds the nearest, largest object, where MSP does best: on the KITTI world's shipped
    models its AUROC there is 80.9 against 55.4 over the split.)"""
    if not np.array_equal(msp.scan_sizes, real.scan_sizes):
        raise ValueError("msp and real were collected on different scans")
    scans = {"msp": msp.per_scan(), "real": real.per_scan()}
    per_scan, pooled = [], {"msp": [], "real": []}
    for i, (a, b) in enumerate(zip(scans["msp"], scans["real"], strict=True)):
        novel = a.target == UNKNOWN
        if not novel.any():
            continue
        row = {"i": i, "novel": int(novel.sum())}
        for method, c in (("msp", a), ("real", b)):
            row[method] = open_set_metrics(novel, c.score)["auroc"]
            pooled[method].append((novel, c.score))
        per_scan.append(row)
    if not per_scan:
        raise ValueError("no scan holds a novel point: nothing to show")
    split_auroc = {m: open_set_metrics(np.concatenate([n for n, _ in v]),
                                       np.concatenate([s for _, s in v]))["auroc"]
                   for m, v in pooled.items()}
    least = np.median([r["novel"] for r in per_scan])
    large = [r for r in per_scan if r["novel"] >= least]
    best = min(large, key=lambda r: sum(abs(r[m] - split_auroc[m]) for m in split_auroc))
    return best["i"]


def render_comparison(m_c, m_o, scan, split: Split, path: Path, device: str = "cpu") -> Path:
    """:func:`comparison_figure` of ``scan`` (:func:`typical_scan_of` picks the test scan) at
    :data:`FIG5_TPR` recall on it."""
    return save_png(comparison_figure(m_c, m_o, scan, split, device=device), path)


def render_score_ranks(m_c, m_o, scan, split: Split, path: Path, device: str = "cpu") -> Path:
    """:func:`score_rank_figure` of ``scan``, the one :func:`render_comparison` shows."""
    return save_png(score_rank_figure(m_c, m_o, scan, split, device), path)


def top_ranked(score: np.ndarray, scored: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Mask of the ``k`` scored points with the highest unknown score; equal scores (a
    saturated probability) are ordered at random, so ties favour no class."""
    idx = np.flatnonzero(scored)
    jitter = np.random.default_rng(seed).random(len(idx))
    top = idx[np.lexsort((jitter, -score[idx]))[:k]]
    mask = np.zeros(len(score), dtype=bool)
    mask[top] = True
    return mask


#: the colours of :func:`score_rank_figure`: a method's top-ranked points, the others
TOP_RGB, REST_RGB = (20, 20, 20), (205, 205, 205)


def score_rank_figure(m_c, m_o, scan, split: Split, device: str = "cpu"):
    """Ground truth | MSP of M_c | REAL of M_o, each score given the same budget: its k
    highest-scored labelled points, k = the scan's number of novel points (a perfect score
    puts exactly the novel object there). No λ_th is involved, so the panels show how well
    each score *orders* the points, what AUROC and AUPR measure."""
    gt = model_labels(scan, split, "eval")
    scored, novel = gt != IGNORE, gt == UNKNOWN
    k = int(novel.sum())
    if k == 0:
        raise ValueError("the scan holds no novel point: nothing to rank")
    cam = focus_camera(scan.xyz, novel)
    uv, _ = cam.project(scan.xyz, 960, 600)
    in_view = (uv[:, 0] >= 0) & (uv[:, 0] < 960) & (uv[:, 1] >= 0) & (uv[:, 1] < 600)
    images = [render_points(scan.xyz, prediction_colors(gt, split), cam, 960, 600, 3.0)]
    titles = [f"ground truth: {k:,} novel points (pink)"]
    for model, method, name in ((m_c, "msp", "MSP of M_c"), (m_o, "real", "REAL of M_o")):
        score = predict_scan(model, scan, method, split.num_old, device)["score"]
        top = top_ranked(score, scored, k)
        auroc = 100 * open_set_metrics(novel[scored], score[scored])["auroc"]
        rgb = np.where(top[:, None], np.uint8(TOP_RGB), np.uint8(REST_RGB)).astype(np.uint8)
        images.append(render_points(scan.xyz, rgb, cam, 960, 600, 3.0))
        titles.append(f"{name}: its {k:,} most unknown points, {(top & ~in_view).sum():,} "
                      f"out of view\n{novel[top].mean():.0%} of them novel "
                      f"(AUROC on this scan {auroc:.1f})")
    callouts = object_callouts(scan.xyz, novel_objects(scan, split), cam, 960, 600)
    legend = [("a score's top-ranked points", TOP_RGB),
              ("the other points (unlabelled ones included)", REST_RGB)]
    return panels(images, titles, callouts=callouts, legend=legend)


def comparison_figure(m_c, m_o, scan, split: Split, recall: float = FIG5_TPR,
                      device: str = "cpu"):
    """Ground truth | M_c | MSP open-set | REAL open-set (Eq. 10) of one scan, each open-set
    panel at the λ_th that flags ``recall`` of the scan's novel points (:func:`scan_thresholds`),
    so what differs is what else each method flags."""
    gt = model_labels(scan, split, "eval")
    msp = predict_scan(m_c, scan, "msp", split.num_old, device)
    real = predict_scan(m_o, scan, "real", split.num_old, device)
    novel, old = gt == UNKNOWN, (gt != UNKNOWN) & (gt != IGNORE)
    th = scan_thresholds({"msp": msp["score"], "real": real["score"]}, novel, recall)
    open_msp = predict_open(msp["pred"], msp["score"], th["msp"])
    open_real = predict_open(real["pred"], real["score"], th["real"])

    def flags(pred: np.ndarray) -> str:  # what the panel shows, in numbers
        return (f"flags {np.mean(pred[novel] == UNKNOWN):.0%} of the novel points "
                f"and {np.mean(pred[old] == UNKNOWN):.0%} of the others")

    labels = [gt, msp["pred"], open_msp, open_real]
    titles = ["ground truth (novel = unknown, pink)", "closed-set M_c",
              f"MSP open-set (λ_th={th['msp']:.3g})\n{flags(open_msp)}",
              f"REAL open-set M_o (λ_th={th['real']:.3g})\n{flags(open_real)}"]
    # the same box on every panel: where the novel object is, whatever each one colours it
    cam = focus_camera(scan.xyz, novel)
    callouts = object_callouts(scan.xyz, novel_objects(scan, split), cam, 960, 600)
    return prediction_panels(scan.xyz, labels, titles, split, camera=cam, width=960,
                             height=600, callouts=callouts)
