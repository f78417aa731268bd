"""The paper's Fig. 5 on our worlds: one test scan through the closed-set model M_c and the
open-set model M_o, MSP's and REAL's open-set predictions (Eq. 10) side by side, and the
same scan with each score's top-ranked points (no λ_th at all)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels, most_novel_scan, novel_objects
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import (
    EQUAL_RECALL,
    pick_model_threshold,
    predict_open,
    predict_scan,
)
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.rendering.figures import panels, save_png
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import (
    focus_camera,
    object_callouts,
    prediction_colors,
    prediction_panels,
)

#: Fig. 5 sets MSP and REAL to the same recall, each at the λ_th that flags this share of the
#: val split's novel points: the panels then differ in what else a method flags. At each
#: method's best-F1 λ_th (Tab. 1's mIoU columns) a near-chance score such as MSP's is best
#: flagging nearly everything or nothing, and the figure compared two arbitrary recalls.
FIG5_TPR = EQUAL_RECALL
_FIG5_RULE = f"{FIG5_TPR:.0%} val recall"


def equal_recall_thresholds(rows: dict[str, dict] | None) -> dict[str, float] | None:
    """λ_th of MSP and REAL at :data:`FIG5_TPR` val recall from their Tab. 1 rows; None for
    rows written before they held it."""
    if rows and all("threshold_equal_recall" in rows[m] for m in ("msp", "real")):
        return {m: rows[m]["threshold_equal_recall"] for m in ("msp", "real")}
    return None


def figure_thresholds(rows: dict[str, dict]) -> tuple[dict[str, float], str]:
    """λ_th of MSP and REAL for a comparison figure from their Tab. 1 rows, and the rule that
    picked them: :data:`FIG5_TPR` val recall, or best val F1 for rows written before they
    held the equal-recall λ_th."""
    thresholds = equal_recall_thresholds(rows)
    if thresholds is not None:
        return thresholds, _FIG5_RULE
    return {m: rows[m]["threshold"] for m in ("msp", "real")}, "best val F1"


def render_comparison(m_c, m_o, val: LidarDataset, test: LidarDataset, split: Split, path: Path,
                      device: str = "cpu", rows: dict[str, dict] | None = None) -> Path:
    """GT | closed-set | MSP open-set | REAL open-set on the test scan with most novel points,
    both open-set panels at the λ_th of :data:`FIG5_TPR` val recall: from the Tab. 1 ``rows``
    where they hold it, else picked on ``val`` here."""
    scan = test[most_novel_scan(test, split)]
    thresholds = equal_recall_thresholds(rows) or {
        m: pick_model_threshold(model, val, split, device, rule="tpr", method=m, tpr=FIG5_TPR)
        for m, model in (("msp", m_c), ("real", m_o))}
    return save_png(comparison_figure(m_c, m_o, scan, split, thresholds, device,
                                      rule=_FIG5_RULE), path)


def render_score_ranks(m_c, m_o, test: LidarDataset, split: Split, path: Path,
                       device: str = "cpu") -> Path:
    """:func:`score_rank_figure` of the scan :func:`render_comparison` shows."""
    scan = test[most_novel_scan(test, split)]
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


def comparison_figure(m_c, m_o, scan, split: Split, thresholds: dict[str, float],
                      device: str = "cpu", rule: str = ""):
    """Ground truth | M_c | MSP open-set | REAL open-set (Eq. 10) of one scan, at the λ_th
    ``thresholds["msp"]`` / ``thresholds["real"]``; ``rule`` says in the titles how they
    were picked."""
    gt = model_labels(scan, split, "eval")
    msp = predict_scan(m_c, scan, "msp", split.num_old, device)
    real = predict_scan(m_o, scan, "real", split.num_old, device)
    th_msp, th_real = thresholds["msp"], thresholds["real"]
    open_msp = predict_open(msp["pred"], msp["score"], th_msp)
    open_real = predict_open(real["pred"], real["score"], th_real)
    novel, old = gt == UNKNOWN, (gt != UNKNOWN) & (gt != IGNORE)

    def flags(pred: np.ndarray) -> str:  # what the panel shows, in numbers
        return (f"flags {np.mean(pred[novel] == UNKNOWN):.0%} of the novel points, "
                f"{np.mean(pred[old] == UNKNOWN):.0%} of the others")

    how = f", {rule}" if rule else ""
    labels = [gt, msp["pred"], open_msp, open_real]
    titles = ["ground truth (novel = unknown, pink)", "closed-set M_c",
              f"MSP open-set (λ_th={th_msp:.2f}{how})\n{flags(open_msp)}",
              f"REAL open-set M_o (λ_th={th_real:.2f}{how})\n{flags(open_real)}"]
    # the same box on every panel: where the novel object is, whatever each one colours it
    cam = focus_camera(scan.xyz, novel)
    callouts = object_callouts(scan.xyz, novel_objects(scan, split), cam, 960, 600)
    return prediction_panels(scan.xyz, labels, titles, split, camera=cam, width=960,
                             height=600, callouts=callouts)
