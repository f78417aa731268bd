"""Metrics of the open-world protocol (paper Sec. 5.1).

* one confusion matrix gives mIoU_old, mIoU_novel and mIoU;
* open-set detection is a binary problem (unknown = positive) over every
  labelled point: AUROC, AUPR as the trapezoid area under the PR curve (the
  authors' evaluation), AUPR as average precision (scikit-learn's definition,
  no interpolation), and the FPR at 95 % TPR.

Ties in the scores are handled by thresholding at distinct score values, so
the curves equal scikit-learn's ``roc_curve`` / ``precision_recall_curve``
(the tests check this).
"""

from __future__ import annotations

import numpy as np

#: the operating point of FPR95, and the default of the target-TPR rule of λ_th
TARGET_TPR = 0.95


def confusion_matrix(target: np.ndarray, pred: np.ndarray, num_classes: int) -> np.ndarray:
    """(K, K) counts, rows = ground truth, columns = prediction; negative targets skipped."""
    valid = (target >= 0) & (target < num_classes)
    if pred[valid].size and (pred[valid].min() < 0 or pred[valid].max() >= num_classes):
        raise ValueError(f"predictions must be in 0..{num_classes - 1}; map other ids first")
    idx = target[valid].astype(np.int64) * num_classes + pred[valid].astype(np.int64)
    return np.bincount(idx, minlength=num_classes**2).reshape(num_classes, num_classes)


def iou_per_class(conf: np.ndarray) -> np.ndarray:
    """IoU = TP / (TP + FP + FN) per class; NaN for classes absent from GT and prediction."""
    tp = np.diag(conf).astype(np.float64)
    denom = conf.sum(0) + conf.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, tp / denom, np.nan)


def miou(conf: np.ndarray, classes: list[int]) -> float:
    """Mean IoU over ``classes`` (model ids), ignoring classes absent from GT and prediction."""
    if not classes:
        return float("nan")
    iou = iou_per_class(conf)[classes]
    return float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan")


def scan_draws(num_scans: int, n_boot: int = 1000, seed: int = 0) -> np.ndarray:
    """(n_boot, S) multiplicities of each scan in each scan-bootstrap resample (S draws with
    replacement); the same ``seed`` gives every caller the same resamples."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(num_scans, np.full(num_scans, 1.0 / num_scans), size=n_boot)


def bootstrap_miou(per_scan: list[np.ndarray], classes: list[int], n_boot: int = 1000,
                   seed: int = 0) -> np.ndarray:
    """(n_boot, M) mIoU over ``classes`` of M models under the same scan resamples.

    ``per_scan[m]`` is model m's (S, K, K) confusion, one matrix per scan, the same S scans
    for every model. Each resample draws S scans with replacement (the scan bootstrap: the
    points of one scan are not independent, the scans of a split are) and every model is
    scored on the same draw, so a column difference is a paired comparison. The mean follows
    :func:`miou`: a class with neither ground truth nor a prediction in a draw is left out;
    NaN where no class is left.
    """
    stack = np.stack([np.asarray(c, np.int64) for c in per_scan])  # (M, S, K, K)
    conf = np.einsum("bs,mskl->bmkl", scan_draws(stack.shape[1], n_boot, seed), stack)
    idx = np.asarray(classes, dtype=np.intp)
    tp = conf[..., idx, idx].astype(np.float64)
    denom = conf.sum(-1)[..., idx] + conf.sum(-2)[..., idx] - tp
    present = denom > 0
    iou = np.where(present, tp / np.maximum(denom, 1), 0.0)
    n = present.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, iou.sum(-1) / n, np.nan)


def percentile_interval(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The central ``level`` percentile interval of bootstrap samples (NaNs left out)."""
    lo, hi = np.nanpercentile(samples, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def binary_curve(is_pos: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, ...]:
    """Cumulative (tp, fp, thresholds) at every distinct score, highest first."""
    order = np.argsort(-score, kind="mergesort")
    s, y = score[order], is_pos[order].astype(np.int64)
    last = np.r_[np.flatnonzero(np.diff(s)), y.size - 1]  # last index of each distinct score
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    return tp, fp, s[last]


def open_set_metrics(is_unknown: np.ndarray, score: np.ndarray) -> dict[str, float]:
    """AUROC, AUPR (trapezoid and AP) and FPR@95%TPR, all in [0, 1]."""
    is_unknown = np.asarray(is_unknown, bool)
    score = np.asarray(score, np.float64)
    n_pos, n_neg = int(is_unknown.sum()), int((~is_unknown).sum())
    if n_pos == 0 or n_neg == 0:
        nan = float("nan")
        return {"auroc": nan, "aupr": nan, "aupr_ap": nan, "fpr95": nan}
    tp, fp, _ = binary_curve(is_unknown, score)
    tpr = np.r_[0.0, tp / n_pos]
    fpr = np.r_[0.0, fp / n_neg]
    auroc = float(np.trapezoid(tpr, fpr))
    precision = tp / (tp + fp)
    recall = tp / n_pos
    # PR curve starting at (recall 0, precision 1), like sklearn's precision_recall_curve
    aupr = float(np.trapezoid(np.r_[1.0, precision], np.r_[0.0, recall]))
    aupr_ap = float(np.sum(np.diff(np.r_[0.0, recall]) * precision))
    fpr95 = float(fpr[1:][np.searchsorted(tp / n_pos, TARGET_TPR, side="left")])
    return {"auroc": auroc, "aupr": aupr, "aupr_ap": aupr_ap, "fpr95": fpr95}


def bootstrap_open_set(is_unknown: np.ndarray, scores: list[np.ndarray],
                       scan_sizes: np.ndarray, n_boot: int = 1000, seed: int = 0,
                       levels: int = 1024, counts: np.ndarray | None = None
                       ) -> dict[str, np.ndarray]:
    """(n_boot, M) AUPR and AUROC (in [0, 1]) of M unknown scores under the same scan
    resamples as :func:`bootstrap_miou`, so a column difference is a paired comparison.

    ``is_unknown`` and each of ``scores`` hold the labelled points of S scans one after the
    other, ``scan_sizes`` (S,) how many each scan has (a :class:`Collected`'s layout). A
    resample scores millions of points, so each score is first cut into at most
    ``2 * levels - 1`` levels (bin edges at the ``levels - 1`` inner quantiles of the unknown
    points' scores and as many of all points'), and the points of one level tie: a resample
    then costs a product of its (S,) scan counts with (S, L) per-level histograms instead of
    a sort. The binned curve is :func:`open_set_metrics` of the level index; ``tests/
    test_metrics.py`` checks how close it is to the exact one. A resample without an unknown
    point, or without a known one, is NaN. ``counts``, a (B, S) array of scan multiplicities,
    replaces the ``n_boot`` resamples (all ones: the split itself).
    """
    pos = np.asarray(is_unknown, bool)
    sizes = np.asarray(scan_sizes, np.int64)
    if sizes.sum() != len(pos) or any(len(sc) != len(pos) for sc in scores):
        raise ValueError(f"every score needs one value per labelled point ({len(pos)}), and "
                         f"scan_sizes must add up to them ({sizes.sum()})")
    if levels < 2:
        raise ValueError(f"levels must be at least 2, not {levels}")
    if counts is not None and (np.ndim(counts) != 2 or np.shape(counts)[1] != len(sizes)
                               or np.min(counts) < 0):
        raise ValueError(f"counts must be a (B, {len(sizes)}) array of scan multiplicities >= 0")
    scan = np.repeat(np.arange(len(sizes)), sizes)
    if counts is None:
        counts = scan_draws(len(sizes), n_boot, seed)
    counts = np.asarray(counts, np.float64)  # (B, S)
    n_boot = len(counts)
    q = np.linspace(0.0, 1.0, levels + 1)[1:-1]
    out = {"aupr": np.full((n_boot, len(scores)), np.nan),
           "auroc": np.full((n_boot, len(scores)), np.nan)}
    for m, sc in enumerate(scores):
        score = np.asarray(sc, np.float64)
        edges = np.unique(np.r_[np.quantile(score, q),
                                np.quantile(score[pos], q) if pos.any() else []])
        level = np.searchsorted(edges, score, side="left")  # 0 .. len(edges), ascending
        n_levels = len(edges) + 1
        flat = scan * n_levels + (n_levels - 1 - level)  # highest level first
        hist = [np.bincount(flat[w], minlength=len(sizes) * n_levels)
                .reshape(len(sizes), n_levels) for w in (pos, ~pos)]
        tp, fp = (np.cumsum(counts @ h, axis=1) for h in hist)  # (B, L)
        n_pos, n_neg = tp[:, -1:], fp[:, -1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            recall, fpr = tp / n_pos, fp / n_neg
            precision = np.where(tp + fp > 0, tp / (tp + fp), 1.0)
        zero = np.zeros((n_boot, 1))
        auroc = np.trapezoid(np.c_[zero, recall], np.c_[zero, fpr], axis=1)
        aupr = np.trapezoid(np.c_[zero + 1.0, precision], np.c_[zero, recall], axis=1)
        ok = (n_pos[:, 0] > 0) & (n_neg[:, 0] > 0)
        out["auroc"][ok, m], out["aupr"][ok, m] = auroc[ok], aupr[ok]
    return out


def pick_threshold(
    is_unknown: np.ndarray, score: np.ndarray, rule: str = "f1", tpr: float = TARGET_TPR
) -> float:
    """λ_th of Eq. 10 chosen on validation data: best F1, or the score at a target TPR."""
    tp, fp, thr = binary_curve(np.asarray(is_unknown, bool), np.asarray(score, np.float64))
    n_pos = max(int(np.sum(is_unknown)), 1)
    if rule == "f1":
        f1 = 2 * tp / (tp + fp + n_pos)
        return float(thr[int(np.argmax(f1))])
    if rule == "tpr":
        return float(thr[min(np.searchsorted(tp / n_pos, tpr, side="left"), thr.size - 1)])
    raise ValueError(f"threshold rule {rule!r} unknown; use 'f1' or 'tpr'")


def unknown_prf(is_unknown: np.ndarray, flagged: np.ndarray) -> dict[str, float]:
    """Precision, recall and IoU of the unknown at one threshold (for the explorer)."""
    tp = float(np.sum(is_unknown & flagged))
    fp = float(np.sum(~is_unknown & flagged))
    fn = float(np.sum(is_unknown & ~flagged))
    return {
        "precision": tp / (tp + fp) if tp + fp else 0.0,
        "recall": tp / (tp + fn) if tp + fn else 0.0,
        "iou": tp / (tp + fp + fn) if tp + fp + fn else 0.0,
    }
