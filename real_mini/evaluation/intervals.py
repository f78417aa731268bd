"""The scan-bootstrap intervals of the tables: Tab. 1's AUPR / AUROC per row and REAL
against the best baseline, the paired mIoU change between two IL models (Tab. 5, the
open-world loop) and an IL model's mIoU_novel as a share of the upper bound's (Tab. 3 / 4).
Each resamples the test scans, not their points: the points of one object rise and fall
together (docs/decisions.md, "IL intervals", "Tab. 1 intervals")."""

from __future__ import annotations

import numpy as np

from real_mini.data.taxonomy import UNKNOWN, Split
from real_mini.evaluation.evaluate import Collected, il_classes, old_class_confusion
from real_mini.evaluation.metrics import (
    bootstrap_miou,
    bootstrap_open_set,
    miou,
    percentile_interval,
)
from real_mini.evaluation.scores import SCORES


def table1_intervals(rows: dict[str, dict], collected: dict[str, Collected],
                     split: Split) -> dict:
    """Tab. 1's test AUPR and AUROC of every scored row with its 95 % interval over 1,000
    scan resamples (:func:`~real_mini.evaluation.metrics.bootstrap_open_set`, seed 0, the
    resamples of the IL tables), and REAL against the best baseline of M_c (MSP, MaxLogit,
    MC-Dropout; the best for each metric and on each resample): its AUPR ratio and AUROC
    margin, point (from ``rows``, Tab. 1's exact test rows) and paired interval. Also the
    mIoU_old of M_c, M_o and the upper bound on the same resamples (``miou_old``) and REAL's
    minus M_c's, paired (``real_vs_closed``): the goal that REAL keeps the old classes.
    ``collected``: each method's test points with their scan boundaries, the same points for
    every method. Where the split holds no unknown point, AUPR and AUROC are undefined and
    only the mIoU_old intervals are given."""
    methods = [m for m in collected if SCORES[m].has_score]
    first = next(iter(collected.values()), None)
    if any(not np.array_equal(c.target, first.target) for c in collected.values()):
        raise ValueError("Tab. 1's intervals need every method scored on the same test points")
    out: dict = {}
    if methods and (first.target == UNKNOWN).any():
        out.update(_open_set_intervals(rows, collected, methods))
    models = [m for m in ("closed", "real", "upper") if m in collected]
    if models:  # the old classes' confusions of each scan (MSP & co. are M_c's predictions)
        old = bootstrap_miou([np.stack([old_class_confusion(c, split)
                                        for c in collected[m].per_scan()]) for m in models],
                             list(range(1, 1 + split.num_old)))
        out["miou_old"] = {m: _interval(100 * old[:, i]) for i, m in enumerate(models)}
        if {"closed", "real"} <= set(models):
            change = old[:, models.index("real")] - old[:, models.index("closed")]
            out["real_vs_closed"] = {
                "miou_old_change": round(rows["real"]["miou_old"] - rows["closed"]["miou_old"], 2),
                "interval": _interval(100 * change)}
    return out


def _interval(values: np.ndarray) -> list[float]:
    return [round(v, 2) for v in percentile_interval(values)]


def _open_set_intervals(rows: dict[str, dict], collected: dict[str, Collected],
                        methods: list[str]) -> dict:
    """The AUPR / AUROC part of :func:`table1_intervals`: ``rows`` and ``real_vs_best``."""
    first = collected[methods[0]]
    samples = bootstrap_open_set(first.target == UNKNOWN, [collected[m].score for m in methods],
                                 first.scan_sizes)
    out: dict = {"rows": {m: {k: _interval(100 * samples[k][:, i]) for k in ("aupr", "auroc")}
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
            "auroc_margin_interval": _interval(margin)}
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


def il_share(upper: np.ndarray, model: np.ndarray, split: Split) -> dict:
    """``model``'s mean mIoU_novel as a percentage of the upper bound's (per-scan confusions
    of the same scans, the same K) with its 95 % paired scan-bootstrap interval: the ratio is
    taken on each resample, so the noise the two share (which objects the draw holds)
    cancels. The IL goal is stated this way (the paper's REAL reaches 63 % on nuScenes).
    Empty where the upper bound's mIoU_novel is 0 or undefined (no share to take)."""
    classes = il_classes(split, upper.shape[-1])["miou_novel"]
    if not classes or upper.shape != model.shape:
        raise ValueError("il_share needs the confusions of two models that know the same "
                         f"novel classes (shapes {upper.shape} and {model.shape})")
    reference = miou(upper.sum(0), classes)
    if not reference > 0:  # no novel point and no novel prediction, or nothing right
        return {}
    samples = bootstrap_miou([upper, model], classes)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(samples[:, 0] > 0, samples[:, 1] / samples[:, 0], np.nan)
    lo, hi = percentile_interval(ratio)
    point = miou(model.sum(0), classes) / reference
    return {"share": round(100 * point, 1), "interval": [round(100 * lo, 1), round(100 * hi, 1)]}


def format_change(change: dict, key: str = "miou") -> str:
    """An :func:`il_change` result as "+1.4 (+0.7 to +2.5)", to 0.1."""
    lo, hi = change["interval"]
    return f"{change[key]:+.1f} ({lo:+.1f} to {hi:+.1f})"


def format_share(share: dict) -> str:
    """An :func:`il_share` result as "76.6 % (71.4-81.3 %)"."""
    lo, hi = share["interval"]
    return f"{share['share']:.1f} % ({lo:.1f}-{hi:.1f} %)"


def with_interval(row: dict, key: str) -> str:
    """``row[key]`` to 0.1, with its bootstrap interval in brackets when ``row["interval"]``
    holds one (:func:`~real_mini.evaluation.evaluate.il_scores`)."""
    lo_hi = row.get("interval", {}).get(key)
    return f"{row[key]:.1f}" + (f" ({lo_hi[0]:.1f}-{lo_hi[1]:.1f})" if lo_hi else "")


def intervals_markdown(result: dict, split_name: str = "test") -> list[str]:
    """Tab. 1's scan-bootstrap intervals (:func:`table1_intervals`) as Markdown lines: a table
    of each scored row and REAL against the best baseline, then a line of the mIoU_old
    intervals. ``result`` holds ``table1`` (the exact rows) and ``table1_intervals``;
    ``split_name`` names the scans they resample."""
    iv, rows = result["table1_intervals"], result["table1"]
    lines = []
    resamples = (f"1,000 resamples of the {split_name} scans (scan bootstrap, the resamples of "
                 "the IL tables)")
    if iv.get("rows"):
        lines += [f"| Method | {split_name} AUPR (95 % interval) | {split_name} AUROC (95 % "
                  "interval) |", "|---|---|---|"]
        for m in (m for m in SCORES if m in iv["rows"]):  # Tab. 1's order (JSON sorts keys)
            (a0, a1), (r0, r1) = iv["rows"][m]["aupr"], iv["rows"][m]["auroc"]
            lines.append(f"| {SCORES[m].display} | {rows[m]['aupr']:.1f} ({a0:.1f}-{a1:.1f}) | "
                         f"{rows[m]['auroc']:.1f} ({r0:.1f}-{r1:.1f}) |")
        text = (f"The interval of each number over {resamples}. For the resamples each score "
                "is cut into about 2,000 levels whose points tie, so an interval can sit a "
                "little off the exact number beside it.")
        vs = iv.get("real_vs_best")
        if vs:
            (lo, hi), (mlo, mhi) = vs["aupr_ratio_interval"], vs["auroc_margin_interval"]
            lines.append(f"| REAL against the best baseline | {vs['aupr_ratio']:.1f}x "
                         f"({lo:.1f}-{hi:.1f}x) | {vs['auroc_margin']:+.1f} ({mlo:+.1f} to "
                         f"{mhi:+.1f}) |")
            names = ", ".join(SCORES[m].display for m in vs["baselines"])
            text += (f" The last row compares REAL on each resample with the best of {names} "
                     "for that metric (paired): its AUPR divided by theirs, its AUROC minus "
                     "theirs.")
        lines += ["", text, ""]
    if iv.get("miou_old"):
        names = {"closed": "M_c", "real": "REAL (M_o)", "upper": "the upper bound"}
        cells = [f"{names[m]} {rows[m]['miou_old']:.1f} ({lo:.1f}-{hi:.1f})"
                 for m, (lo, hi) in iv["miou_old"].items()]
        ch = iv.get("real_vs_closed")
        over = "the same resamples" if iv.get("rows") else resamples
        lines += [f"{split_name.capitalize()} mIoU_old on {over}: " + ", ".join(cells) + (
            f"; REAL minus M_c {ch['miou_old_change']:+.1f} ({ch['interval'][0]:+.1f} to "
            f"{ch['interval'][1]:+.1f}, paired)" if ch else "") + ".", ""]
    return lines
