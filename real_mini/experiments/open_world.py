"""The open-world loop (beyond the paper): flag, discover, annotate, learn, repeat.

Starting from M_o, each round

1. flags unknown points on the training scans (Eq. 10, λ_th from the OSeg val split),
2. groups them into objects (Open3D DBSCAN, :func:`discover_unknowns`),
3. lets a simulated annotator label only the discovered objects of the class
   introduced this round (:func:`simulate_annotator`),
4. runs one REAL incremental step on those labels (``novel_labels``).

The result is compared with the paper's setting, where every novel point of
the introduced class is labelled (the sequential run of Tab. 5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.labels import save_labels
from real_mini.data.taxonomy import IGNORE, Split, get_split
from real_mini.evaluation.discovery import (
    discover_unknowns,
    discovery_recall,
    simulate_annotator,
)
from real_mini.evaluation.evaluate import (
    closed_confusion,
    il_scores,
    pick_model_threshold,
    predict_scan,
)
from real_mini.evaluation.intervals import format_change, il_change
from real_mini.experiments.oseg import PROTOCOLS, Protocol, train_or_reuse
from real_mini.model.network import load_checkpoint
from real_mini.progress import tqdm
from real_mini.training.config import Incremental, Runtime, Synthesis, TrainConfig


def discovery_round(
    checkpoint: str, data: LidarDataset, split: Split, step: int, threshold: float,
    eps: float = 0.8, min_points: int = 15, device: str = "cpu",
) -> tuple[dict[str, np.ndarray], dict]:
    """Labels of the discovered objects on every scan of ``data`` and how much was found."""
    model, _ = load_checkpoint(checkpoint, split=split)
    labels, found, total, n_obj, false_obj, labelled, novel_pts = {}, 0, 0, 0, 0, 0, 0
    for i in tqdm(range(len(data)), desc=f"discover step {step}", leave=False):
        scan = data[i]
        r = predict_scan(model, scan, "real", split.num_old, device)
        objects = discover_unknowns(scan.xyz, r["score"] >= threshold, r["score"], eps,
                                    min_points)
        labels[data.names()[i]] = simulate_annotator(scan, objects, split, step)
        rec = discovery_recall(scan, objects, split, known=step - 1)
        found, total = found + rec["found"], total + rec["novel_objects"]
        n_obj, false_obj = n_obj + rec["objects"], false_obj + rec["false_objects"]
        given = model_labels(scan, split, "incremental", step=step)
        labelled += int((labels[data.names()[i]] != IGNORE).sum())
        novel_pts += int((given != IGNORE).sum())
    stats = {"step": step, "novel_objects": total, "found_objects": found,
             "discovered_objects": n_obj, "false_objects": false_obj,
             "labelled_share_of_new_class_points": round(labelled / max(novel_pts, 1), 4)}
    return labels, stats


def run_open_world(oseg: dict, il: dict, out: str | Path, mode: str = "quick",
                   device: str = "cpu", force: bool = False,
                   protocol: Protocol | None = None) -> dict:
    """The loop over every novel class of a world, next to the all-labels sequential run;
    ``protocol`` replaces the one ``mode`` names."""
    world = oseg["world"]
    rounds = open_world_rounds(world, oseg["data"], oseg["checkpoints"]["open-real"], out, mode,
                               device, force, protocol)
    return write_open_world(world, rounds, il, out)


def open_world_rounds(world: str, data: str | Path, open_real: str, out: str | Path,
                      mode: str = "quick", device: str = "cpu", force: bool = False,
                      protocol: Protocol | None = None, rounds: int | None = None,
                      all_labels: bool = False) -> list[dict]:
    """The first ``rounds`` rounds (every novel class if None) of the loop from M_o
    (``open_real``), trained into ``<out>/runs/<world>/``; ``protocol`` replaces the one
    ``mode`` names. With ``all_labels`` each round skips discovery and learns from every
    label of its class, as in the paper's Tab. 5, for the comparison."""
    root = Path(data)
    split = get_split(world)
    proto = (protocol or PROTOCOLS[mode]).for_world(world)
    runs = Path(out) / "runs" / world
    train_set, test = open_dataset(root, "train"), open_dataset(root, "test")
    val = open_dataset(root, "val")
    init, done, before = open_real, [], None
    recall = {} if proto.discovery_tpr is None else {"rule": "tpr", "tpr": proto.discovery_tpr}
    discovery = {"rule": f"{100 * proto.discovery_tpr:.0f} % val TPR" if recall else "best val F1",
                 "min_points": proto.discovery_min_points}
    for k in range(1, (rounds or len(split.novel)) + 1):
        name = f"loop-all-{k}" if all_labels else f"loop-{k}"
        stats, label_file = {"step": k}, None
        if not all_labels:  # each round flags with its own model's λ_th, picked on val
            threshold = pick_model_threshold(load_checkpoint(init)[0], val, split, device,
                                             **recall)
            labels, stats = discovery_round(init, train_set, split, k, threshold,
                                            min_points=proto.discovery_min_points, device=device)
            stats["threshold"] = threshold
            stats["discovery"] = dict(discovery)
            label_file = str(save_labels(runs / f"{name}-labels.npz", labels))
        cfg = TrainConfig(stage="incremental", data=str(root), out=str(runs / name),
                          world=world, init=init, epochs=proto.sequential_epochs,
                          rc_lr_scale=proto.il_rc_lr_scale, batch_size=proto.batch_size,
                          seed=proto.seed, lovasz=proto.lovasz,
                          syn=Synthesis(lambda_syn=proto.il_lambda_syn),
                          il=Incremental(step=k, novel_labels=label_file),
                          runtime=Runtime(device=device, threads=proto.threads))
        init = str(train_or_reuse(cfg, force))
        model, _ = load_checkpoint(init, split=split)
        per_scan = closed_confusion(model, test, split, len(split.novel), device, per_scan=True)
        stats["test"] = il_scores(per_scan, split)
        if before is not None:  # round 1 starts from M_o, which knows no novel class
            stats["test"]["change"] = il_change(before, per_scan, split, "miou_novel")
        before = per_scan
        done.append(stats)
    return done


def write_open_world(world: str, rounds: list[dict], il: dict, out: str | Path) -> dict:
    """The loop's result beside Tab. 5's all-labels steps (``il``), as
    ``<out>/open_world_<world>.json`` and ``.md``."""
    result = {"world": world, "rounds": rounds, "all_labels": il.get("sequential", [])}
    out = Path(out)
    write_json_atomic(out / f"open_world_{world}.json", result)
    write_bytes_atomic(out / f"open_world_{world}.md",
                       open_world_markdown(result, get_split(world)).encode())
    return result


def open_world_markdown(result: dict, split: Split) -> str:
    lines = [f"### The open-world loop, {result['world']} world: discovered objects only vs all "
             "novel labels (test)", "",
             "| step | class | objects found / novel objects | false objects | labelled share "
             "| mIoU_novel (discovered) | mIoU_novel (all labels) | mIoU_old (discovered) "
             "| mIoU_old (all labels) |", "|---|---|---|---|---|---|---|---|---|"]
    full = {s["step"]: s["test"] for s in result["all_labels"]}
    for r in result["rounds"]:
        f = full.get(r["step"], {})
        lines.append(
            f"| {r['step']} | {split.novel[r['step'] - 1]} | {r['found_objects']} / "
            f"{r['novel_objects']} | {r['false_objects']} | "
            f"{100 * r['labelled_share_of_new_class_points']:.0f} % | "
            f"{r['test']['miou_novel']:.1f} | {f.get('miou_novel', float('nan')):.1f} | "
            f"{r['test']['miou_old']:.1f} | {f.get('miou_old', float('nan')):.1f} |")
    how = result["rounds"][0].get("discovery") if result["rounds"] else None
    rule = (f"at {how['rule']}, objects of at least {how['min_points']} points" if how
            else "on val")
    lines += ["", "λ_th of each round: " + ", ".join(f"{r['threshold']:.3f}" for r in
                                                  result["rounds"])
              + f" (each model's own, {rule}); mIoU_novel averages over all four novel "
              "classes, so it climbs as classes are added."]
    changes = [r for r in result["rounds"] if "change" in r["test"]]
    if changes:
        lines += ["", "mIoU_novel change (discovered) from the round before, with its 95 % paired "
                  "scan-bootstrap interval (both models on each resample of the test scans): "
                  + "; ".join(f"round {r['step']} "
                              f"{format_change(r['test']['change'], 'miou_novel')}"
                              for r in changes) + "."]
    return "\n".join(lines) + "\n"
