"""Helpers of the course notebooks (``notebooks/0*.ipynb``): small, seeded, CPU-sized.

Notebooks call these so that no cell carries more than a few lines of logic.
Every figure uses one image size (:data:`RENDER_SIZE`), so the process-wide
Open3D renderer is never resampled.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from torch.nn import functional as F

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.generate import generate_world
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split, Taxonomy
from real_mini.evaluation.evaluate import collect, pick_model_threshold, predict_scan
from real_mini.evaluation.metrics import open_set_metrics
from real_mini.model.network import RealNet, load_checkpoint
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import score_colors
from real_mini.rendering.figures import panels
from real_mini.rendering.renderer import render_points, scan_colors
from real_mini.rendering.views import (
    class_legend,
    focus_camera,
    prediction_colors,
    prediction_legend,
    prediction_panels,
)
from real_mini.training.losses import calibration_loss
from real_mini.training.synthesis import synthesize_unknowns
from real_mini.training.trainer import TrainConfig

REPO = Path(__file__).resolve().parents[2]
#: where the lead ships pre-trained course checkpoints (``kitti_closed.pt``, ``kitti_open.pt``).
CHECKPOINTS = REPO / "data_samples" / "checkpoints"
#: scratch folder of the notebooks (worlds, live runs); safe to delete. ``_work`` under the
#: directory the kernel starts in (a notebook's own folder in Jupyter and under nbval), or
#: ``$REAL_MINI_WORK``: never inside the installed package.
WORK = Path(os.environ.get("REAL_MINI_WORK") or Path.cwd() / "_work").resolve()
#: a backbone small enough to train in about a minute on 2 cores.
TINY_MODEL = {"widths": [8, 16, 32], "feat_dim": 32}
TINY_SIZES = {"train": 8, "val": 2, "test": 4}
RENDER_SIZE = {"width": 960, "height": 600}


def tiny_world(out: str | Path | None = None, sizes: dict[str, int] | None = None,
               seed: int = 0, world: str = "kitti") -> Path:
    """Generate (or reuse) a small KITTI-like (or nuScenes-like) world for live training."""
    default = WORK / ("world" if world == "kitti" else f"world_{world}")
    out = Path(out) if out is not None else default
    return generate_world(world, out, sizes or TINY_SIZES, seed=seed, progress=False)


def load_or_train(
    stage: str, root: Path, retrain: bool = False, init: str | Path | None = None,
    work: str | Path | None = None, split: Split | None = None, **train_kw,
) -> tuple[RealNet, Path]:
    """A shipped checkpoint (``data_samples/checkpoints/kitti_<stage>.pt``) or a live run.

    ``retrain=False`` loads the shipped checkpoint when it exists (only M_c and M_o of
    the KITTI world are shipped); otherwise (or
    with ``retrain=True``) the stage is trained into ``<work>/<run name>``, or
    reused when a finished run of the same config is already there (a run of
    another config in that scratch folder is deleted and retrained).
    """
    from real_mini.experiments.oseg import train_or_reuse  # heavy imports stay lazy

    shipped = CHECKPOINTS / f"kitti_{stage}.pt"
    course_stage = stage in ("closed", "open") and train_kw.get("world", "kitti") == "kitti"
    if not retrain and course_stage and shipped.is_file():
        print(f"loading the shipped checkpoint {shipped.relative_to(REPO)}")
        return load_checkpoint(shipped, split=split, stage=stage)[0], shipped
    name = train_kw.pop("name", stage)
    out = Path(work) if work is not None else WORK / "runs"
    cfg = TrainConfig(stage=stage, data=str(root), out=str(out / name), init=None if init is None
                      else str(init), model=dict(TINY_MODEL) if stage != "open" else {},
                      **train_kw)
    # the scratch folder: a run made with another config (or an older trainer) is replaced
    path = train_or_reuse(cfg, force=True)
    return load_checkpoint(path, split=split, stage=stage)[0], path


def most_novel_scan(data: LidarDataset, split: Split) -> int:
    """Index of the scan with the most novel (eval-unknown) points."""
    counts = [int((model_labels(data[i], split, "eval") == UNKNOWN).sum())
              for i in range(len(data))]
    return int(np.argmax(counts))


# ------------------------------------------------------------------ notebook 1
def scan_summary(scan: Scan, taxonomy: Taxonomy) -> dict:
    """Points, beams, range and remission of a scan, and its five largest classes."""
    xyz, rem = scan.xyz, scan.remission
    out = {"points": len(scan), "beams": None if scan.ring is None else int(scan.ring.max()) + 1,
           "range_m": (round(float(np.linalg.norm(xyz, axis=1).min()), 1),
                       round(float(np.linalg.norm(xyz, axis=1).max()), 1)),
           "remission": (round(float(rem.min()), 2), round(float(rem.max()), 2))}
    if scan.semantic is not None:
        tid = taxonomy.lut()[scan.semantic]
        counts = np.bincount(np.clip(tid, 0, None), minlength=taxonomy.num_classes + 1)[1:]
        top = np.argsort(-counts, kind="stable")[:5]
        out["top_classes"] = {taxonomy.class_names[i]: round(float(counts[i] / len(scan)), 3)
                              for i in top if counts[i]}
    return out


def render_views(scan: Scan, taxonomy: Taxonomy, cameras: dict[str, Camera],
                 color_by: str = "label", point_size: float = 2.0) -> Figure:
    """One panel per named camera, with the class legend (or the colour bar)."""
    rgb, bar = scan_colors(scan, taxonomy, color_by)
    images = [render_points(scan.xyz, rgb, cam, point_size=point_size, **RENDER_SIZE)
              for cam in cameras.values()]
    legend = class_legend(taxonomy, [scan]) if color_by == "label" else None
    return panels(images, list(cameras), legend=legend, colorbar=bar)


def side_by_side(scans: list[Scan], titles: list[str], taxonomy: Taxonomy,
                 camera: Camera | None = None) -> Figure:
    """Several scans through one camera and one palette (e.g. synthetic vs real)."""
    cam = camera or Camera.chase()
    images = [render_points(s.xyz, scan_colors(s, taxonomy)[0], cam, point_size=2.0,
                            **RENDER_SIZE) for s in scans]
    return panels(images, titles, legend=class_legend(taxonomy, scans))


# ------------------------------------------------------------------ notebook 2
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
    for method, model in models.items():
        c = collect(model, data, split, method, desc=method)
        out[method] = (c.target == UNKNOWN, c.score)
    return out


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


# ------------------------------------------------------------------ notebook 3
def fit_logits(logits: torch.Tensor, target: torch.Tensor, lambda_cal: float = 0.1,
               steps: int = 200, lr: float = 0.5) -> torch.Tensor:
    """Minimise L_cal (Eq. 5-7) over the logits themselves: where does it push them?"""
    z = logits.clone().requires_grad_(True)
    opt = torch.optim.SGD([z], lr=lr)
    for _ in range(steps):
        loss, _, _ = calibration_loss(z, target, lambda_cal)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return z.detach()


def describe_logits(logits: torch.Tensor, names: list[str]) -> list[str]:
    """One line per point: softmax probabilities and the ranking of the classes."""
    p = F.softmax(logits, 1)
    lines = []
    for row in p:
        order = torch.argsort(row, descending=True).tolist()
        probs = " ".join(f"{names[j]}={row[j]:.2f}" for j in range(len(names)))
        lines.append(f"{probs}   ranking: {' > '.join(names[j] for j in order)}")
    return lines


def synthesis_figure(scan: Scan, split: Split, seed: int = 0, p_syn: float = 1.0,
                     mode: str = "plain") -> tuple[Figure, np.ndarray]:
    """Fig. 4 pattern: a scan before / after unknown-object synthesis (Sec. 4.2), pink = unknown.

    Returns the figure and the scale factor of every synthesized object.
    """
    labels = model_labels(scan, split, "closed")
    res = synthesize_unknowns(scan.points, labels, scan.instance, split.model_ids(split.k_syn),
                              np.random.default_rng(seed), p_syn=p_syn, mode=mode)
    cam = focus_camera(scan.xyz, res.mask, distance=30.0)
    images = [render_points(scan.xyz, prediction_colors(labels, split), cam, point_size=3.0,
                            **RENDER_SIZE),
              render_points(res.points[:, :3], prediction_colors(res.labels, split), cam,
                            point_size=3.0, **RENDER_SIZE)]
    legend = prediction_legend([labels, res.labels], split)
    fig = panels(images, ["before: training labels (novel class void = light grey)",
                          f"after: {res.scales.size} car(s) rescaled -> unknown (pink)"],
                 legend=legend)
    return fig, res.scales


# ------------------------------------------------------------------ notebook 4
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


# ------------------------------------------------------------------ notebook 5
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
    from matplotlib.patches import Rectangle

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
    ax.scatter(scan.xyz[:, 0], scan.xyz[:, 1], s=0.2, c="0.75", rasterized=True)
    flagged = open_pred == UNKNOWN
    ax.scatter(scan.xyz[flagged, 0], scan.xyz[flagged, 1], s=1.0, c="#ff3d63")
    for k, o in enumerate(objects):
        lab = new[o.indices]
        ok = (lab != IGNORE).mean() >= 0.5
        ax.add_patch(Rectangle(tuple(o.box_min[:2]), *o.size[:2], fill=False, lw=1.5,
                               ec="green" if ok else "darkorange"))
        ax.annotate(str(k), tuple(o.box_max[:2]), fontsize=9)
    lo = np.min([o.box_min[:2] for o in objects] + [np.full(2, -15.0)], axis=0) - 3.0
    hi = np.max([o.box_max[:2] for o in objects] + [np.full(2, 15.0)], axis=0) + 3.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title("bird's-eye view (pink: flagged points); box green = labelled by the\n"
                 "annotator this step, orange = not", fontsize=9)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)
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


def open_world_loop(root: Path, init: str | Path, split: Split, threshold: float, steps: int,
                    labels: str = "discovered", work: str | Path | None = None,
                    **train_kw) -> list[dict]:
    """``steps`` rounds of discover -> annotate -> REAL IL step, each from the previous model.

    ``labels="discovered"``: the simulated annotator labels only the objects that
    DBSCAN finds among the flagged points (:func:`discovery_round`, saved with
    :func:`save_labels` and passed as ``novel_labels``); ``labels="all"``: every
    point of the new class is labelled (the paper's assumption). Each round
    reports the discovery counts and the test metrics (mIoU_novel over all
    novel classes, so it climbs as classes are added, as in Tab. 5).
    """
    from real_mini.data.dataset import open_dataset
    from real_mini.data.labels import save_labels
    from real_mini.evaluation.evaluate import il_metrics
    from real_mini.experiments.open_world import discovery_round

    work = Path(work) if work is not None else WORK / f"runs_{split.taxonomy.name}"
    train, test = open_dataset(root, "train"), open_dataset(root, "test")
    rounds, ckpt = [], str(init)
    for k in range(1, steps + 1):
        stats: dict = {"step": k, "class": split.novel[k - 1]}
        extra = {}
        if labels == "discovered":
            found, counts = discovery_round(ckpt, train, split, k, threshold)
            stats.update(counts)
            extra["novel_labels"] = str(save_labels(work / f"loop-{k}-labels.npz", found))
        model, path = load_or_train("incremental", root, init=ckpt, split=split, work=work,
                                    name=f"loop-{labels}-{k}", world=split.taxonomy.name,
                                    step=k, method="real", **extra, **train_kw)
        ckpt = str(path)
        stats["pseudo_labels"] = load_checkpoint(path, split=split)[1].get("pseudo_label_quality")
        m = il_metrics(model, test, split, len(split.novel))
        stats["test"] = {key: round(float(m[key]), 1) for key in ("miou", "miou_novel",
                                                                   "miou_old")}
        stats["iou"] = m["iou"]
        stats["model"], stats["checkpoint"] = model, ckpt
        rounds.append(stats)
    return rounds


def loop_strip(scan: Scan, split: Split, m_c: RealNet, m_o: RealNet, steps: list[dict],
               thresholds: list[float]) -> Figure:
    """Paper Fig. 7: GT | closed-set M_c | open-set M_o | after each IL step, unknown pink.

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
    return panels(images, titles, legend=legend, ncols=len(images), panel_width=5.0)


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
