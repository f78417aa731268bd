"""Inference (Eq. 9-10) and the OSeg protocol of Tab. 1.

The unknown score of every method (MSP, MaxLogit, MC-Dropout, REAL, the upper
bound; the closed-set row has none: its JSON holds 0, the paper's first row, and its
tables print –)
is an entry of :data:`real_mini.evaluation.scores.SCORES`.

Protocol: AUROC / AUPR over all labelled points of the evaluation scans with
novel = positive; mIoU_old from the closed-set prediction (Eq. 9) on old-class
points. ``miou_novel`` is the IoU of the unknown class and ``miou`` the mIoU
over old + unknown under the open-set prediction of Eq. 10, with λ_th picked
on the validation split (best F1), never on test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.metrics import (
    TARGET_TPR,
    bootstrap_miou,
    confusion_matrix,
    iou_per_class,
    miou,
    open_set_metrics,
    percentile_interval,
    pick_threshold,
)
from real_mini.evaluation.scores import SCORES, ScanOutput
from real_mini.model.network import RealNet
from real_mini.progress import tqdm


@torch.no_grad()
def predict_scan(
    model: RealNet, scan: Scan, method: str, num_old: int, device: str = "cpu"
) -> dict:
    """Closed-set prediction (model ids, Eq. 9 / 14) and the method's unknown score.

    ``num_old`` (C) is needed by the upper bound, whose columns after C are novel.
    """
    pred, scores = scan_scores(model, scan, [method], num_old, device)
    return {"pred": pred, "score": scores[method]}


@torch.no_grad()
def scan_scores(
    model: RealNet, scan: Scan, methods: list[str], num_old: int, device: str = "cpu"
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The closed-set prediction and the unknown score of each of ``methods``, all from
    one forward pass (MC-Dropout adds its dropout samples)."""
    unknown = [m for m in methods if m not in SCORES]
    if unknown:
        raise ValueError(f"method {unknown[0]!r} unknown; use one of {', '.join(SCORES)}")
    out, points, batch = model.forward_scan(scan.points, device)
    pred = model.predict_closed(out).cpu().numpy()
    s = ScanOutput(model, out, points, batch, num_old)
    return pred, {m: SCORES[m].fn(s).float().cpu().numpy() for m in methods}


@torch.no_grad()
def class_probabilities(model: RealNet, scan: Scan, device: str = "cpu") -> np.ndarray:
    """(N, 1 + C + n) softmax per point in model-id order: Eq. 2 / 3 for a model with RCs
    (column 0 the unknown), the closed-set softmax for M_c (column 0 then 0)."""
    out, _, _ = model.forward_scan(scan.points, device)
    if model.config.num_redundant > 0:
        return torch.softmax(model.logits_open(out), 1).float().cpu().numpy()
    p = torch.softmax(model.logits_closed(out), 1).float().cpu().numpy()
    return np.concatenate([np.zeros((len(p), 1), np.float32), p], 1)


def predict_open(pred_closed: np.ndarray, score: np.ndarray, threshold: float) -> np.ndarray:
    """Eq. 10: the closed-set class unless the unknown score reaches λ_th, then 0."""
    return np.where(score >= threshold, UNKNOWN, pred_closed)


@dataclass
class Collected:
    target: np.ndarray  # model ids in the eval view: novel -> UNKNOWN, void -> IGNORE
    pred: np.ndarray  # closed-set prediction
    score: np.ndarray  # unknown score
    # labelled points of each scan, in the data set's order (None: one pool of points)
    scan_sizes: np.ndarray | None = None

    def per_scan(self) -> list[Collected]:
        """One :class:`Collected` per scan (the arrays split at :attr:`scan_sizes`)."""
        if self.scan_sizes is None:
            raise ValueError("these points were collected without their scan boundaries")
        if self.scan_sizes.sum() != len(self.target):
            raise ValueError(f"scan_sizes add up to {self.scan_sizes.sum()} points, not to the "
                             f"{len(self.target)} collected")
        cuts = np.cumsum(self.scan_sizes)[:-1]
        return [Collected(t, p, s) for t, p, s in zip(np.split(self.target, cuts),
                                                     np.split(self.pred, cuts),
                                                     np.split(self.score, cuts), strict=True)]


def collect(
    model: RealNet, data: LidarDataset, split: Split, method: str, device: str = "cpu",
    max_scans: int | None = None, desc: str = "", step: int = 0,
) -> Collected:
    """Per-point targets, predictions and scores; ``step`` novel classes count as known."""
    return collect_methods(model, data, split, [method], device, max_scans,
                           desc or f"eval {method}", step)[method]


def collect_methods(
    model: RealNet, data: LidarDataset, split: Split, methods: list[str], device: str = "cpu",
    max_scans: int | None = None, desc: str = "", step: int = 0,
) -> dict[str, Collected]:
    """:func:`collect` for several methods of one model, one forward pass per scan."""
    n = len(data) if max_scans is None else min(max_scans, len(data))
    targets, preds, scores = [], [], {m: [] for m in methods}
    for i in tqdm(range(n), desc=desc or "eval", leave=False):
        scan = data[i]
        t = model_labels(scan, split, "eval", step=step)
        pred, score = scan_scores(model, scan, methods, split.num_old, device)
        keep = t != IGNORE
        targets.append(t[keep])
        preds.append(pred[keep])
        for m in methods:
            scores[m].append(score[m][keep])
    target, pred = np.concatenate(targets), np.concatenate(preds)
    sizes = np.array([len(t) for t in targets])
    return {m: Collected(target, pred, np.concatenate(scores[m]), sizes) for m in methods}


def pick_model_threshold(model: RealNet, val: LidarDataset, split: Split, device: str = "cpu",
                         rule: str = "f1", method: str = "real", max_scans: int | None = None,
                         tpr: float = TARGET_TPR) -> float:
    """λ_th of Eq. 10 for THIS model on the val split: after IL step k the unknown score
    changes scale (λ_th of M_o and of M_1 can differ tenfold), so every model needs its own.
    With no unknown class left, returns 1.0 + max score (nothing is flagged). ``rule``:
    best F1, or ``"tpr"``: the score that flags the share ``tpr`` of the val unknowns."""
    c = collect(model, val, split, method, device, max_scans, step=model.config.num_promoted,
                desc=f"val threshold {method}")
    return threshold_of(c, rule, tpr)


def threshold_of(c: Collected, rule: str = "f1", tpr: float = TARGET_TPR) -> float:
    """λ_th from collected val scores (see :func:`pick_model_threshold`)."""
    if not (c.target == UNKNOWN).any():
        return float(c.score.max(initial=0.0)) + 1.0
    return pick_threshold(c.target == UNKNOWN, c.score, rule, tpr)


def old_class_confusion(c: Collected, split: Split) -> np.ndarray:
    """(1 + C, 1 + C) confusion of the closed-set prediction (Eq. 9) on the old-class points:
    what mIoU_old is computed from. The upper bound also predicts the novel classes; on an
    old-class point that is a miss (counted as 'unknown')."""
    k = 1 + split.num_old
    pred = np.where(c.pred >= k, UNKNOWN, c.pred)
    return confusion_matrix(np.where(c.target == UNKNOWN, IGNORE, c.target), pred, k)


def present_classes(conf: np.ndarray, split: Split) -> list[int]:
    """Old-class model ids with ground-truth points in ``conf``."""
    return [c for c in range(1, 1 + split.num_old) if conf[c].sum() > 0]


def class_report(conf: np.ndarray, split: Split, top: int = 2) -> dict:
    """mIoU_old over the present old classes, and per class its IoU, its share of the
    points and the ``top`` classes its points are most often predicted as."""
    iou = iou_per_class(conf)
    present = present_classes(conf, split)
    total = sum(conf[c].sum() for c in present)
    names = split.model_classes
    classes = {}
    for c in present:
        row = conf[c].astype(np.float64) / conf[c].sum()
        others = [j for j in np.argsort(-row) if j != c and row[j] > 0][:top]
        classes[names[c]] = {"iou": round(100 * float(iou[c]), 1),
                             "share": round(100 * float(conf[c].sum()) / total, 2),
                             "confused_with": [[names[j], round(100 * float(row[j]), 1)]
                                               for j in others]}
    return {"miou_old": round(100 * float(np.mean([iou[c] for c in present])), 1),
            "classes": classes}


#: the models whose old classes Tab. 1's per-class table shows, in its column order
PER_CLASS_MODELS = {"closed": "M_c", "real": "REAL (M_o)", "upper": "Upper bound"}
#: issue 17's goal for M_c: every old class holding at least this share (%) of the old-class
#: test points at an IoU of at least PER_CLASS_GOAL_IOU
PER_CLASS_GOAL_SHARE, PER_CLASS_GOAL_IOU = 0.1, 40.0


def per_class_report(collected: dict, split: Split) -> dict[str, dict]:
    """Test IoU, share and main confusions of each old class (:func:`class_report`) for
    M_c, REAL's M_o and the upper bound, from the closed-set predictions Tab. 1 scored."""
    return {m: class_report(old_class_confusion(collected[m], split), split)["classes"]
            for m in PER_CLASS_MODELS if m in collected}


def scans_named(result: dict, split_name: str | None = None,
                scene: str | None = None) -> tuple[str, str]:
    """How a result's tables name the scans they score: its split (``split_name``, else the
    result's own, else test) and its scene (``scene``, else the result's own, a data set's
    ``<root> scans``, else its world)."""
    return (split_name or result.get("split_name", "test"),
            scene or result.get("scene", f"{result['world']} world"))


def per_class_markdown(result: dict, split_name: str | None = None,
                       scene: str | None = None) -> list[str]:
    """The per-class table of Tab. 1 and the old classes that miss the per-class goal; the
    scans are named by :func:`scans_named`."""
    per = result["per_class"]
    models = [m for m in PER_CLASS_MODELS if m in per]
    ref = per["closed"]
    split_name, scene = scans_named(result, split_name, scene)
    lines = [f"### Tab. 1 per class: {split_name} IoU of the old classes, {scene}", "",
             "| class | share of old-class points | " + " | ".join(
                 f"{PER_CLASS_MODELS[m]} IoU" for m in models) + " | M_c: predicted as |",
             "|---|---|" + "---|" * len(models) + "---|"]
    for name, c in ref.items():
        conf = ", ".join(f"{n} {p:.0f} %" if p >= 0.5 else f"{n} <1 %"
                         for n, p in c["confused_with"]) or "–"
        lines.append(f"| {name} | {c['share']:.2f} % | " + " | ".join(
            f"{per[m][name]['iou']:.1f}" if name in per[m] else "–" for m in models)
            + f" | {conf} |")
    short = [n for n, c in ref.items()
             if c["share"] >= PER_CLASS_GOAL_SHARE and c["iou"] < PER_CLASS_GOAL_IOU]
    lines += ["", f"Old classes with at least {PER_CLASS_GOAL_SHARE:g} % of the points below "
              f"IoU {PER_CLASS_GOAL_IOU:g} for M_c: " + (", ".join(short) or "none") + ".", ""]
    return lines


def oseg_metrics(c: Collected, split: Split, method: str, threshold: float | None) -> dict:
    """Every number of a Tab. 1 row (in %, like the paper), plus the threshold used."""
    is_unknown = c.target == UNKNOWN
    k = 1 + split.num_old
    old_ids = list(range(1, k))
    pred = np.where(c.pred >= k, UNKNOWN, c.pred)
    row = {"miou_old": 100 * miou(old_class_confusion(c, split), old_ids)}
    if not SCORES[method].has_score:
        row.update(aupr=0.0, aupr_ap=0.0, auroc=0.0, fpr95=100.0, miou_novel=0.0,
                   miou=100 * miou(confusion_matrix(c.target, pred, k), list(range(k))),
                   threshold=None)
        return row
    m = open_set_metrics(is_unknown, c.score)
    row.update({key: 100 * v for key, v in m.items()})
    if SCORES[method].model == "upper":
        pred_open = pred  # its novel predictions are already mapped to "unknown"
    else:
        pred_open = predict_open(pred, c.score, threshold if threshold is not None else 0.5)
    conf_open = confusion_matrix(c.target, pred_open, k)
    iou = iou_per_class(conf_open)
    row.update(miou_novel=100 * float(np.nan_to_num(iou[UNKNOWN])),
               miou=100 * miou(conf_open, list(range(k))), threshold=threshold)
    return row


def evaluate_method(
    model: RealNet, val: LidarDataset | None, test: LidarDataset, split: Split, method: str,
    device: str = "cpu", max_scans: int | None = None,
) -> tuple[dict, Collected]:
    """One Tab. 1 row on ``test``, λ_th picked on ``val`` (best F1), and the test scores.

    The row's ``"val"`` holds the same metrics on the val split (at the same λ_th),
    where design choices between variants are made without looking at test.
    """
    return evaluate_methods(model, val, test, split, [method], device, max_scans)[method]


def evaluate_methods(
    model: RealNet, val: LidarDataset | None, test: LidarDataset, split: Split,
    methods: list[str], device: str = "cpu", max_scans: int | None = None,
) -> dict[str, tuple[dict, Collected]]:
    """:func:`evaluate_method` for several methods of one model, one forward pass per scan."""
    step = model.config.num_promoted
    cv = None if val is None else collect_methods(model, val, split, methods, device,
                                                  max_scans, "val", step)
    ct = collect_methods(model, test, split, methods, device, max_scans, "test", step)
    results = {}
    for method in methods:
        threshold = None
        if cv is not None and SCORES[method].has_score and SCORES[method].model != "upper":
            threshold = threshold_of(cv[method])
        row = oseg_metrics(ct[method], split, method, threshold)
        if cv is not None:
            row["val"] = oseg_metrics(cv[method], split, method, threshold)
        results[method] = (row, ct[method])
    return results


def table1_markdown(results: dict[str, dict[str, dict]], split_name: str = "test") -> str:
    """Tab. 1 layout: per world AUPR / AUROC / mIoU_old for each method, scored on the
    ``split_name`` scans."""
    worlds = list(results)
    head = "| Method | " + " | ".join(f"{w} AUPR | {w} AUPR (AP) | {w} AUROC | {w} FPR95 | "
                                      f"{w} mIoU_old" for w in worlds) + " |"
    sep = "|---|" + "---|" * (5 * len(worlds))
    lines = [head, sep]

    def num(v: float) -> str:  # nan: no novel point in the split, the metric is undefined
        return "–" if np.isnan(v) else f"{v:.1f}"

    undefined = False
    for method, score in SCORES.items():
        if not any(method in results[w] for w in worlds):
            continue
        cells = []
        for w in worlds:
            r = results[w].get(method)
            if r is None:
                cells += ["–"] * 5
            elif not score.has_score:  # its JSON holds the paper's 0 / 100; no score, no metric
                cells += ["–"] * 4 + [num(r["miou_old"])]
            else:
                cells += [num(r[k]) for k in ("aupr", "aupr_ap", "auroc", "fpr95", "miou_old")]
                undefined |= bool(np.isnan(r["auroc"]))
        lines.append(f"| {score.display} | " + " | ".join(cells) + " |")
    if undefined:
        lines += ["", f"–: the {split_name} split has no point of a novel class, so AUPR, "
                      "AUROC and FPR95 are undefined there."]
    return "\n".join(lines) + "\n"


def closed_confusion(
    model: RealNet, data: LidarDataset, split: Split, step: int = 0, device: str = "cpu",
    max_scans: int | None = None, per_scan: bool = False,
) -> np.ndarray:
    """(K, K) confusion of the closed-set prediction (Eq. 9 / 14) after ``step`` novel classes
    are known, K = 1 + C + step; (S, K, K), one per scan, with ``per_scan``. Points of the novel
    classes not learned yet are left out (they can only be 'unknown', which the closed-set
    prediction does not have)."""
    k = 1 + split.num_old + step
    n = len(data) if max_scans is None else min(max_scans, len(data))
    conf = np.zeros((n, k, k), dtype=np.int64)
    for i in tqdm(range(n), desc=f"eval IL step {step}", leave=False):
        scan = data[i]
        target = model_labels(scan, split, "eval", step=step)
        out, _, _ = model.forward_scan(scan.points, device)
        pred = model.predict_closed(out).cpu().numpy()
        pred = np.where(pred >= k, UNKNOWN, pred)  # a class not scored yet is a miss
        conf[i] = confusion_matrix(np.where(target == UNKNOWN, IGNORE, target), pred, k)
    return conf if per_scan else conf.sum(0)


def il_metrics(
    model: RealNet, data: LidarDataset, split: Split, step: int, device: str = "cpu",
    max_scans: int | None = None, intervals: bool = False,
) -> dict:
    """Closed-set IL metrics after ``step`` novel classes are known (Eq. 14, Tab. 3-5).

    A model that never learned a novel class (M_c) scores 0 IoU on it, as in the paper.
    ``intervals`` adds the 95 % scan-bootstrap interval of each mean (:func:`il_scores`).
    """
    per_scan = closed_confusion(model, data, split, step, device, max_scans, per_scan=True)
    return il_scores(per_scan, split, intervals)


def il_classes(split: Split, k: int) -> dict[str, list[int]]:
    """The model ids each IL mean averages over, for K = 1 + C + known novel classes."""
    old = list(range(1, 1 + split.num_old))
    novel = list(range(1 + split.num_old, k))
    return {"miou_old": old, "miou_novel": novel, "miou": old + novel}


def il_scores(per_scan: np.ndarray, split: Split, intervals: bool = False) -> dict:
    """:func:`il_metrics` from per-scan (S, K, K) confusions. With ``intervals``, ``interval``
    holds the 95 % percentile interval of each mean over 1,000 scan resamples
    (:func:`~real_mini.evaluation.metrics.bootstrap_miou`, seed 0): how far the split's
    handful of objects lets the number move."""
    conf = per_scan.sum(0)
    classes = il_classes(split, len(conf))
    iou = iou_per_class(conf)
    out = {key: 100 * miou(conf, c) for key, c in classes.items()}
    out["iou"] = {split.model_classes[c]: (None if np.isnan(iou[c]) else round(100 * iou[c], 2))
                  for c in classes["miou"]}
    if intervals:  # none for a mean without classes (NaN): nothing to resample
        out["interval"] = {key: [round(100 * v, 2) for v in
                                 percentile_interval(bootstrap_miou([per_scan], c)[:, 0])]
                           for key, c in classes.items() if np.isfinite(out[key])}
    return out
