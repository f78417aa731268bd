"""REAL on real LiDAR: a SemanticKITTI root with few labelled scans.

The paper's claim is about real scans (Sec. 5). This study asks three things of a real
root (``../shared/real_scans/semantickitti_mini``: 40 train scans, a val split with the
novel class), all measured on its val split:

* **Tab. 1 on real scans** (:func:`real_mini.experiments.oseg.run_oseg` with
  :data:`REAL_PROTOCOL`): M_c, MSP, MaxLogit, MC-Dropout and REAL, plus the L_cal / L_syn
  and synthesis ablations. M_c starts from a synthetic world's M_c when one is given.
* **Zero-shot transfer** (:func:`zero_shot`): the world's M_c, never trained on a real
  scan, per class with the classes it confuses each one with.
* **Do the worlds earn their place?** (:func:`learning_curve`): M_c trained on 5 ... 40 real
  scans, from scratch and from the world's M_c, every point with the same number of
  optimizer steps, so both inits get equal real-data training time.

mIoU_old here averages the old classes with ground-truth points in the val split (a
class the val scans do not hold cannot be scored, only predicted by mistake).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split, get_split
from real_mini.evaluation.evaluate import class_report, closed_confusion
from real_mini.experiments.oseg import PROTOCOLS, Protocol, run_oseg, train_or_reuse
from real_mini.experiments.oseg_tables import oseg_markdown
from real_mini.model.network import RealNet, load_checkpoint
from real_mini.rendering.figures import save_png
from real_mini.rendering.plots import learning_curve_plot
from real_mini.training.config import Runtime, TrainConfig

WORLD = "kitti"  # a SemanticKITTI root takes the KITTI world's split (18 old + other-vehicle)
#: the OSeg protocol on a few real scans. M_o's recipe is the full protocol's for the KITTI
#: world, picked on that world's val split, so nothing is picked on the real val scans; REAL
#: is trained with three seeds, as its spread on 10 val scans is wide (docs/decisions.md,
#: "Real scans"). No upper bound: the train scans of the mini set hold no novel point, so it
#: would learn the same classes as M_c.
REAL_PROTOCOL = Protocol({}, closed_epochs=32, open_epochs=4, upper_epochs=32, lovasz=1.0,
                         recipe={WORLD: PROTOCOLS["full"].recipe[WORLD]}, recipe_seeds=(1, 2),
                         upper=False)
#: train-scan counts of the learning curve
CURVE_SCANS = (5, 10, 20, 40)


def evaluate_closed(model: RealNet, root: str | Path, split: Split, device: str = "cpu") -> dict:
    """:func:`class_report` of a closed-set model on the val split of ``root``."""
    return class_report(closed_confusion(model.eval(), open_dataset(root, "val"), split,
                                         device=device), split)


def zero_shot(checkpoint: str | Path, root: str | Path, device: str = "cpu") -> dict:
    """A world's M_c on the real val scans, never trained on one."""
    split = get_split(WORLD)
    model, _ = load_checkpoint(checkpoint, split=split, stage="closed")
    return evaluate_closed(model, root, split, device)


def novel_share(data: LidarDataset, split: Split) -> float:
    """Novel points in % of the labelled points of ``data`` (the positives of Tab. 1)."""
    novel = labelled = 0
    for i in range(len(data)):
        t = model_labels(data[i], split, "eval")
        novel += int((t == UNKNOWN).sum())
        labelled += int((t != IGNORE).sum())
    return round(100 * novel / max(labelled, 1), 2)


def spread(names: list[str], n: int) -> list[str]:
    """``n`` of ``names`` evenly spaced: consecutive frames look alike, so the first n
    scans of a sequence-ordered split would cover one or two places."""
    idx = np.unique(np.linspace(0, len(names) - 1, min(n, len(names))).round().astype(int))
    return [names[i] for i in idx]


def train_seconds(checkpoint: Path) -> float:
    """Seconds the run's epochs took, from its log (also for a reused run)."""
    lines = (checkpoint.parent / "train_log.jsonl").read_text().splitlines()
    return sum(json.loads(line)["seconds"] for line in lines if line.strip())


def learning_curve(
    root: str | Path, out: str | Path, world_closed: str | None, steps: int,
    counts: tuple[int, ...] = CURVE_SCANS, protocol: Protocol = REAL_PROTOCOL,
    device: str = "cpu", force: bool = False,
) -> list[dict]:
    """Val mIoU_old of M_c trained on ``counts`` real scans, from scratch and (when
    ``world_closed`` is given) from the world's M_c, each with ``steps`` optimizer steps.

    The point of all train scans with the study's init is the study's M_c itself
    (``<out>/runs/kitti/closed``, the same run key), so it is not trained twice."""
    split = get_split(WORLD)
    names = open_dataset(root, "train").names()
    inits = {"scratch": None} | ({"world": str(world_closed)} if world_closed else {})
    points = []
    for n in counts:
        subset = spread(names, n)
        scans = None if len(subset) == len(names) else subset
        epochs = max(1, round(steps / len(subset)))
        for label, init in inits.items():
            study_mc = scans is None and init == (str(world_closed) if world_closed else None)
            name = "closed" if study_mc else f"curve-{label}-{n}"
            cfg = TrainConfig(stage="closed", data=str(root), world=WORLD, init=init,
                              out=str(Path(out) / "runs" / WORLD / name), epochs=epochs,
                              scans=scans, batch_size=protocol.batch_size,
                              lovasz=protocol.lovasz, seed=protocol.seed,
                              runtime=Runtime(device=device))
            path = train_or_reuse(cfg, force)
            model, _ = load_checkpoint(path, split=split)
            report = evaluate_closed(model, root, split, device)
            points.append({"init": label, "scans": len(subset), "epochs": epochs,
                           "steps": epochs * len(subset), "train_s": round(train_seconds(path), 1),
                           **report})
    return points


def run_real(
    root: str | Path, out: str | Path, world_closed: str | Path | None = None,
    device: str = "cpu", force: bool = False, curve: bool = True,
) -> dict:
    """The whole study; writes ``<out>/real.json``, ``<out>/real.md`` and the figures."""
    root, out = Path(root), Path(out)
    world_closed = str(world_closed) if world_closed else None
    timings = {}
    t0 = time.time()
    result: dict = {"data": str(root), "world_closed": world_closed,
                    "scans": {name: len(open_dataset(root, name)) for name in ("train", "val")},
                    "novel_share": novel_share(open_dataset(root, "val"), get_split(WORLD))}
    if world_closed:
        result["zero_shot"] = zero_shot(world_closed, root, device)
    timings["zero-shot"] = time.time() - t0
    t0 = time.time()
    oseg = run_oseg(WORLD, out, "real", data=str(root), device=device, force=force,
                    protocol=REAL_PROTOCOL, closed_init=world_closed)
    split = get_split(WORLD)
    m_c, _ = load_checkpoint(oseg["checkpoints"]["closed"], split=split)
    result["closed"] = evaluate_closed(m_c, root, split, device)
    result["oseg"] = oseg
    # from the runs' logs, so that a rerun reusing them still reports what training took
    result["train_s"] = {name: round(train_seconds(Path(path)), 1)
                         for name, path in oseg["checkpoints"].items()}
    timings["OSeg (M_c, M_o, evaluation)"] = time.time() - t0
    if curve:
        t0 = time.time()
        steps = REAL_PROTOCOL.closed_epochs * len(open_dataset(root, "train"))
        result["curve"] = learning_curve(root, out, world_closed, steps, CURVE_SCANS,
                                         REAL_PROTOCOL, device, force)
        save_png(learning_curve_plot(result["curve"]), out / "renders" / "real_curve.png")
        timings["learning curve"] = time.time() - t0
    result["timings_s"] = {k: round(v) for k, v in timings.items()}
    write_json_atomic(out / "real.json", result)
    write_bytes_atomic(out / "real.md", real_markdown(result).encode())
    return result


def present_miou_old(oseg: dict) -> dict[str, float]:
    """M_c's and REAL's mIoU_old over the old classes with ground truth in the val scans (the
    study's definition, as :func:`evaluate_closed`): the mean of Tab. 1's per-class IoUs.
    Tab. 1's own mIoU_old also counts an old class the val scans lack, at IoU 0, wherever a
    model predicts it."""
    return {m: float(np.mean([c["iou"] for c in oseg["per_class"][m].values()]))
            for m in ("closed", "real")}


def present_classes_markdown(oseg: dict) -> str:
    """:func:`present_miou_old` beside Tab. 1's mIoU_old, where the two differ."""
    rows, per, present = oseg["table1"], oseg["per_class"], present_miou_old(oseg)
    text = (f"Over the {len(per['closed'])} old classes with ground truth in the val scans (the "
            "study's mIoU_old, the mean of the per-class table below): "
            f"M_c {present['closed']:.1f}, REAL {present['real']:.1f}.")
    lost = {m: present[m] - rows[m]["miou_old"] for m in present}
    if max(lost.values()) >= 0.5:
        text += (" Tab. 1's mIoU_old also averages in, at IoU 0, every old class these scans "
                 "lack that a model predicts somewhere: "
                 + ", ".join(f"{'M_c' if m == 'closed' else 'REAL'} {rows[m]['miou_old']:.1f}"
                             for m in present) + ".")
    return text


def real_markdown(result: dict) -> str:
    """The study's tables: Tab. 1 on the val split, M_c per class, zero-shot, the curve."""
    oseg = result["oseg"]
    # the study's data set has the paper's val = test split (a result from before run_oseg
    # recorded its split name is one)
    tables = oseg_markdown(oseg, split_name=oseg.get("split_name", "val"),
                           scene="real scans").rstrip().splitlines()
    # the stage times of a rerun that reused its runs are not what training took: the
    # training seconds from the runs' logs follow instead
    lines = [line for line in tables if not line.startswith("Time (s):")] + [""]
    if "per_class" in oseg:
        at = next(i for i, x in enumerate(lines) if x.startswith("### Tab. 1 per class"))
        lines[at:at] = [present_classes_markdown(oseg), ""]
    if "train_s" in result:
        lines += ["Training time from the runs' logs (s): " + ", ".join(
            f"{name} {sec:.0f}" for name, sec in result["train_s"].items()), ""]
    reports = [("M_c (this study)", result["closed"])]
    if "zero_shot" in result:
        reports.append(("zero-shot world M_c", result["zero_shot"]))
    lines += ["### M_c per class on the real val scans", "",
              "| class | share of points | " + " | ".join(
                  f"{name} IoU | {name}: predicted as" for name, _ in reports) + " |",
              "|---|---|" + "---|---|" * len(reports)]
    classes = result["closed"]["classes"]  # in model-id order (the JSON sorts its keys)
    for cls in (c for c in get_split(WORLD).model_classes if c in classes):
        c = classes[cls]
        cells = [f"{c['share']:.2f} %"]
        for _, r in reports:
            rc = r["classes"][cls]
            conf = ", ".join(f"{n} {p:.0f} %" for n, p in rc["confused_with"]) or "–"
            cells += [f"{rc['iou']:.1f}", conf]
        lines.append(f"| {cls} | " + " | ".join(cells) + " |")
    cells = [cell for _, r in reports for cell in (f"**{r['miou_old']:.1f}**", "")]
    lines.append("| **mIoU_old** | | " + " | ".join(cells) + " |")
    if "curve" in result:
        lines += ["", "### Learning curve: val mIoU_old against real train scans "
                      "(equal optimizer steps)", "",
                  "| scans | " + " | ".join(sorted({p["init"] for p in result["curve"]},
                                                  reverse=True)) + " | steps |",
                  "|---|---|" + "---|" * (len({p["init"] for p in result["curve"]}))]
        for n in sorted({p["scans"] for p in result["curve"]}):
            at = {p["init"]: p for p in result["curve"] if p["scans"] == n}
            lines.append(f"| {n} | " + " | ".join(
                f"{at[k]['miou_old']:.1f}" for k in sorted(at, reverse=True))
                + f" | {next(iter(at.values()))['steps']} |")
    if "curve" in result:
        lines += ["", "Training time of the curve's runs from their logs (s): " + ", ".join(
            f"{p['init']} {p['scans']} {p['train_s']:.0f}" for p in result["curve"])]
    t = result["timings_s"]
    lines += ["", "Wall time of this call (s; reused runs are not retrained): "
              + ", ".join(f"{k} {v}" for k, v in t.items())]
    return "\n".join(lines) + "\n"
