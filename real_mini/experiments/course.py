"""Helpers of the course notebooks (``notebooks/0*.ipynb``): small, seeded, CPU-sized.

Notebooks call these so that no cell carries more than a few lines of logic.
Every figure uses one image size (:data:`RENDER_SIZE`), so the process-wide
Open3D renderer is never resampled.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from torch.nn import functional as F

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.generate import generate_world
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split, Taxonomy
from real_mini.evaluation.evaluate import collect, predict_scan
from real_mini.evaluation.metrics import open_set_metrics, pick_threshold
from real_mini.model.network import RealNet, load_checkpoint
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import score_colors
from real_mini.rendering.figures import legend_for, panels
from real_mini.rendering.renderer import render_points, scan_colors
from real_mini.rendering.views import focus_camera
from real_mini.training.losses import calibration_loss
from real_mini.training.synthesis import synthesize_unknowns
from real_mini.training.trainer import TrainConfig
from real_mini.widgets.explorer import prediction_rgb as prediction_colors

REPO = Path(__file__).resolve().parents[2]
#: where the lead ships pre-trained course checkpoints (``kitti_closed.pt``, ``kitti_open.pt``).
CHECKPOINTS = REPO / "data_samples" / "checkpoints"
#: scratch folder of the notebooks (worlds, live runs); safe to delete.
WORK = REPO / "notebooks" / "_work"
#: a backbone small enough to train in about a minute on 2 cores.
TINY_MODEL = {"widths": [8, 16, 32], "feat_dim": 32}
TINY_SIZES = {"train": 8, "val": 2, "test": 4}
RENDER_SIZE = {"width": 960, "height": 600}


def tiny_world(out: str | Path | None = None, sizes: dict[str, int] | None = None,
               seed: int = 0) -> Path:
    """Generate (or reuse) a small KITTI-like world for live training."""
    out = Path(out) if out is not None else WORK / "world"
    return generate_world("kitti", out, sizes or TINY_SIZES, seed=seed, progress=False)


def load_or_train(
    stage: str, root: Path, retrain: bool = False, init: str | Path | None = None,
    work: str | Path | None = None, split: Split | None = None, **train_kw,
) -> tuple[RealNet, Path]:
    """A shipped checkpoint (``data_samples/checkpoints/kitti_<stage>.pt``) or a live run.

    ``retrain=False`` loads the shipped checkpoint when it exists; otherwise (or
    with ``retrain=True``) the stage is trained into ``<work>/<run name>``, or
    reused when a finished run of the same config is already there (a run of
    another config in that scratch folder is deleted and retrained).
    """
    from real_mini.experiments.oseg import train_or_reuse  # heavy imports stay lazy

    shipped = CHECKPOINTS / f"kitti_{stage}.pt"
    if not retrain and shipped.is_file():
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


def class_legend(taxonomy: Taxonomy, scans: list[Scan]) -> list:
    """Legend entries (name, rgb) of the training classes present in ``scans``."""
    ids = np.unique(np.concatenate([taxonomy.lut()[s.semantic] for s in scans]))
    ids = [int(i) for i in ids if i > 0]
    return legend_for([taxonomy.class_names[i - 1] for i in ids], taxonomy.palette_array()[ids])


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
    shown = [int(i) for i in np.unique(np.r_[gt, r["pred"]]) if i != IGNORE]
    legend = legend_for([split.model_classes[i] for i in shown],
                        np.stack([prediction_colors(np.array([i]), split)[0] for i in shown]))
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
    """λ_th of Eq. 10 picked on the validation split (best F1 of the unknown), never on test."""
    c = collect(model, val, split, method, desc=f"val {method}")
    return round(pick_threshold(c.target == UNKNOWN, c.score, "f1"), 3)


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
    shown = [int(i) for i in np.unique(np.r_[labels, res.labels]) if i != IGNORE]
    legend = legend_for([split.model_classes[i] for i in shown],
                        np.stack([prediction_colors(np.array([i]), split)[0] for i in shown]))
    fig = panels(images, ["before: training labels (novel class void = light grey)",
                          f"after: {res.scales.size} car(s) rescaled -> unknown (pink)"],
                 legend=legend)
    return fig, res.scales


def orbit_around(xyz: np.ndarray, mask: np.ndarray, distance: float = 24.0) -> Camera:
    """An orbit camera looking at the masked points from the sensor's side."""
    c = xyz[mask].mean(0) if mask.any() else np.zeros(3)
    az = math.degrees(math.atan2(-c[1], -c[0]))
    return Camera.orbit(az, 32.0, distance, center=tuple(float(v) for v in c))
