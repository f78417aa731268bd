"""The scan-bootstrap intervals of the tables: Tab. 1's AUPR / AUROC per row and REAL
against the best baseline, and the paired mIoU change between two IL models (Tab. 5, the
open-world loop). Each resamples the test scans, not their points: the points of one object
rise and fall together (docs/decisions.md, "IL intervals", "Tab. 1 intervals")."""

from __future__ import annotations

import numpy as np

from real_mini.data.taxonomy import UNKNOWN, Split
from real_mini.evaluation.evaluate import Collected, il_classes
from real_mini.evaluation.metrics import (
    bootstrap_miou,
    bootstrap_open_set,
    miou,
    percentile_interval,
)
from real_mini.evaluation.scores import SCORES


def table1_intervals(rows: dict[str, dict], collected: dict[str, Collected]) -> dict:
    """Tab. 1's test AUPR and AUROC of every scored row with its 95 % interval over 1,000
    scan resamples (:func:`~real_mini.evaluation.metrics.bootstrap_open_set`, seed 0, the
    resamples of the IL tables), and REAL against the best baseline of M_c (MSP, MaxLogit,
    MC-Dropout; the best for each metric and on each resample): its AUPR ratio and AUROC
    margin, point (from ``rows``, Tab. 1's exact test rows) and paired interval.
    ``collected``: each method's test points with their scan boundaries, the same points for
    every method. Empty where the split holds no unknown point (every metric is undefined)."""
    methods = [m for m in collected if SCORES[m].has_score]
    if not methods:
        return {}
    first = collected[methods[0]]
    if any(not np.array_equal(collected[m].target, first.target) for m in methods):
        raise ValueError("Tab. 1's intervals need every method scored on the same test points")
    if not (first.target == UNKNOWN).any():
        return {}
    samples = bootstrap_open_set(first.target == UNKNOWN, [collected[m].score for m in methods],
                                 first.scan_sizes)

    def interval(values: np.ndarray) -> list[float]:
        return [round(v, 2) for v in percentile_interval(values)]

    out: dict = {"rows": {m: {k: interval(100 * samples[k][:, i]) for k in ("aupr", "auroc")}
                          for i, m in enumerate(methods)}}
    base = [i for i, m in enumerate(methods) if SCORES[m].model == "closed"]
    if "real" in methods and base:
        real, names = methods.index("real"), [methods[i] for i in base]
        best = {k: max(rows[m][k] for m in names) for k in ("aupr", "auroc")}
        # NaN on a resample without an unknown point, for every score alike: the intervals
        # are over the resamples that hold one
        aupr, auroc = samples["aupr"], samples["auroc"]
        ratio = aupr[:, real] / aupr[:, base].max(1)
        margin = 100 * (auroc[:, real] - auroc[:, base].max(1))
        out["real_vs_best"] = {
            "baselines": names,
            "aupr_ratio": round(rows["real"]["aupr"] / best["aupr"], 3),
            "aupr_ratio_interval": [round(v, 3) for v in percentile_interval(ratio)],
            "auroc_margin": round(rows["real"]["auroc"] - best["auroc"], 2),
            "auroc_margin_interval": interval(margin)}
    return out


def il_change(before: np.ndarray, after: np.ndarray, split: Split, key: str = "miou") -> dict:
    """The mean ``key`` (``miou``, ``miou_old``, ``miou_novel``) of ``after`` minus that of
    ``before`` (per-scan confusions of the same scans, the same K) and its 95 % paired
    scan-bootstrap interval: both models scored on each resample."""
    classes = il_classes(split, before.shape[-1])[key]
    samples = bootstrap_miou([before, after], classes)
    point = miou(after.sum(0), classes) - miou(before.sum(0), classes)
    lo, hi = percentile_interval(samples[:, 1] - samples[:, 0])
    return {key: round(100 * point, 2), "interval": [round(100 * lo, 2), round(100 * hi, 2)]}


def format_change(change: dict, key: str = "miou") -> str:
    """An :func:`il_change` result as "+1.4 (+0.7 to +2.5)", to 0.1."""
    lo, hi = change["interval"]
    return f"{change[key]:+.1f} ({lo:+.1f} to {hi:+.1f})"
