"""Learning per CPU second: test mIoU_old of M_c against its training wall-clock time.

Each recipe trains the closed-set model M_c of the quick KITTI world through
:func:`real_mini.training.trainer.train` with a whole schedule (warm-up,
cosine decay, precise BatchNorm) fitted to each budget: the number of epochs
is the budget divided by the seconds of one timing epoch, so every point of
the curve is what a user gets who trains for that long, not a snapshot in the
middle of a longer run. The recipes alternate budget by budget, so a drift of
the machine's load over the run does not favour one of them. The seconds
reported are the ones the run's ``train_log.jsonl`` records; the mIoU is
measured on the test split.

:data:`RECIPES` holds the reference (the backbone and recipe of the checkpoints
shipped before this benchmark existed) and the current defaults, so both are
measured in the same run on the same machine.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

#: name -> TrainConfig overrides. ``reference``: the plain U-Net on x, y, z, a loss over
#: every point and the former peak rate 2e-3 (on today's warm-up + cosine schedule).
RECIPES: dict[str, dict] = {
    "reference": {"model": {"backbone": "range_unet"}, "point_fraction": 1.0, "lr": 2e-3},
    "default": {},
}
DESCRIPTIONS = {
    "reference": "range_unet on x, y, z; loss on every point; peak lr 2e-3",
    "default": "range_resunet on yaw-invariant inputs; loss on 1/4 of the points; peak lr 4e-3",
}
BUDGETS_S = (60, 120, 300, 600)
QUICK_BUDGETS_S = (30, 60)


def _train_seconds(run: Path) -> float:
    lines = (run / "train_log.jsonl").read_text().splitlines()
    return float(sum(json.loads(line)["seconds"] for line in lines))


def _test_miou(checkpoint: Path, test, split) -> tuple[float, dict[str, float]]:
    from real_mini.data.dataset import model_labels
    from real_mini.evaluation.metrics import confusion_matrix, iou_per_class
    from real_mini.model.network import load_checkpoint

    model, _ = load_checkpoint(checkpoint, split=split, stage="closed")
    k = 1 + split.num_old
    conf = np.zeros((k, k), np.int64)
    for i in range(len(test)):
        scan = test[i]
        out, _, _ = model.forward_scan(scan.points)
        conf += confusion_matrix(model_labels(scan, split, "closed"),
                                 model.predict_closed(out).numpy(), k)
    iou = iou_per_class(conf)[1:]
    present = conf.sum(1)[1:] > 0
    per_class = {name: round(float(v) * 100, 1)
                 for name, v, p in zip(split.old, iou, present, strict=True) if p}
    return float(np.nanmean(np.where(present, iou, np.nan)) * 100), per_class


def bench_learning(quick: bool = False, work: str | Path | None = None) -> dict:
    """For each recipe and budget: epochs, training seconds and test mIoU_old of M_c."""
    from real_mini.data.dataset import open_dataset
    from real_mini.data.generate import generate_world
    from real_mini.data.taxonomy import get_split
    from real_mini.experiments.oseg import PROTOCOLS
    from real_mini.training.trainer import TrainConfig, train

    budgets = QUICK_BUDGETS_S if quick else BUDGETS_S
    tmp = Path(work) if work else Path(tempfile.mkdtemp(prefix="real-mini-learning-"))
    sizes = PROTOCOLS["quick"].sizes
    root = generate_world("kitti", tmp / "world", sizes, progress=False)
    split, test = get_split("kitti"), open_dataset(root, "test")
    result: dict = {"world": "kitti", "sizes": sizes, "budgets_s": list(budgets), "recipes": {}}

    def config(name: str, out: Path, epochs: int) -> TrainConfig:
        return TrainConfig(stage="closed", data=str(root), out=str(out), world="kitti",
                           epochs=epochs, **RECIPES[name])

    try:
        per_epoch = {}
        for name in RECIPES:
            timing = tmp / f"{name}-timing"
            train(config(name, timing, 1))
            per_epoch[name] = _train_seconds(timing)
            shutil.rmtree(timing)
            result["recipes"][name] = {"overrides": RECIPES[name],
                                       "seconds_per_epoch": round(per_epoch[name], 2),
                                       "points": []}
        # budget by budget, the recipes side by side: the machine's load drifts over the
        # run, and alternating keeps it from favouring one recipe
        for budget in budgets:
            for name in RECIPES:
                epochs = max(1, round(budget / per_epoch[name]))
                run = tmp / f"{name}-{budget}"
                t0 = time.perf_counter()
                final = train(config(name, run, epochs))
                wall = time.perf_counter() - t0
                miou, per_class = _test_miou(final, test, split)
                result["recipes"][name]["points"].append({
                    "budget_s": budget, "epochs": epochs,
                    "train_s": round(_train_seconds(run), 1), "wall_s": round(wall, 1),
                    "miou_old": round(miou, 1), "per_class": per_class})
                shutil.rmtree(run)
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)
    return result


def plot_learning(learning: dict, path: str | Path) -> Path:
    """Test mIoU_old against training seconds, one line per recipe."""
    from matplotlib.figure import Figure

    from real_mini.rendering.figures import save_png

    fig = Figure(figsize=(6.4, 4.0), dpi=100)
    ax = fig.subplots()
    for name, rec in learning["recipes"].items():
        xs = [p["train_s"] / 60 for p in rec["points"]]
        ys = [p["miou_old"] for p in rec["points"]]
        ax.plot(xs, ys, marker="o", label=f"{name}: {DESCRIPTIONS.get(name, rec['overrides'])}")
    ax.set_xlabel("training time of M_c (CPU minutes, 2 cores)")
    ax.set_ylabel("test mIoU_old (%)")
    ax.set_title(f"Learning per CPU second, quick {learning['world']} world "
                 f"({learning['sizes']['train']} train scans)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save_png(fig, path)
