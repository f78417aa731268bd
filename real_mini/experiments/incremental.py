"""The incremental-learning experiments of the paper on our benchmark.

* Tab. 3 (KITTI world, 18 + 1) and Tab. 4 (nuScenes world, 12 + 4 at once):
  closed-set, upper bound, Finetune, Feature extraction, LwF and REAL, each
  evaluated on val and test (mIoU, mIoU_novel, mIoU_old);
* Tab. 5 / Fig. 7: the nuScenes world learns its four novel classes one at a
  time (REAL_1 .. REAL_4), each step from the previous model, with per-class IoU;
* REAL's ablations (:data:`REAL_ABLATIONS`): a pseudo-label confidence
  threshold (the reference code uses none), the unknown filter on the pseudo
  labels (off by default), BatchNorm statistics updated during IL (the full
  protocol only: the quick one has no time for them);
* the rendered strip GT | closed-set | open-set | after each IL step.

Models come from :mod:`real_mini.experiments.oseg` (M_c, M_o, the upper
bound) and are reused when already trained.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from real_mini.data.dataset import model_labels, most_novel_scan, novel_objects, open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.taxonomy import UNKNOWN, Split, get_split
from real_mini.evaluation.evaluate import (
    closed_confusion,
    il_metrics,
    il_scores,
    pick_model_threshold,
    predict_open,
    predict_scan,
    scans_named,
)
from real_mini.evaluation.intervals import (
    format_change,
    format_share,
    il_change,
    il_share,
    with_interval,
)
from real_mini.experiments.oseg import PROTOCOLS, Protocol, train_or_reuse
from real_mini.model.network import load_checkpoint
from real_mini.rendering.figures import save_png
from real_mini.rendering.views import focus_camera, object_callouts, prediction_panels
from real_mini.training.trainer import TrainConfig

METHOD_NAMES = {"closed": "Closed-set", "upper": "Upper bound", "finetune": "Finetune",
                "feature": "Feature extraction", "lwf": "LwF", "real": "REAL",
                "real_th": "REAL, pseudo labels >= 0.9 confidence",
                "real_filter": "REAL, unknown filter on pseudo labels (Eq. 10)",
                "real_bn": "REAL, BatchNorm statistics updated in IL"}
#: REAL's ablations in Tab. 3 / 4: run name -> the TrainConfig fields they change
REAL_ABLATIONS = {"real_th": {"pseudo_threshold": 0.9},
                  "real_filter": {"pseudo_unknown_filter": True},
                  "real_bn": {"freeze_bn": False}}


def il_runs(world: str, root: str | Path, out: str | Path, proto: Protocol, open_real: str,
            device: str = "cpu") -> dict[str, TrainConfig]:
    """Every training run of :func:`run_il`, in the order it trains them: the Tab. 3 / Tab. 4
    methods (all novel classes in one step from M_o, ``open_real``), REAL's ablations, and
    Tab. 5's chain ``seq:1`` .. ``seq:n`` (one class per step, each from the last one's
    ``model.pt``; the nuScenes world only). Each trains into ``<out>/runs/<world>/``."""
    runs = Path(out) / "runs" / world
    n = len(get_split(world).novel)

    def cfg(name: str, init: str, step: int, method: str = "real", epochs: int | None = None,
            **kw) -> TrainConfig:
        # the raised RC rate is REAL's: at x30 the baselines' new-class logit swamps the
        # old classes (Feature extraction and LwF fell to mIoU_old 0; docs/decisions.md)
        scale = proto.il_rc_lr_scale if method == "real" else 1.0
        if method == "real":
            kw = {"lambda_syn": proto.il_lambda_syn, **kw}
        return TrainConfig.from_dict(dict(
            stage="incremental", data=str(root), out=str(runs / name), world=world, init=init,
            step=step, epochs=epochs or proto.il_epochs, method=method, rc_lr_scale=scale,
            batch_size=proto.batch_size, seed=proto.seed, device=device, threads=proto.threads,
            lovasz=proto.lovasz, **kw))

    planned = {method: cfg(f"il-{method}", open_real, n, method=method)
               for method in ("finetune", "feature", "lwf", "real")}
    for name, fields in REAL_ABLATIONS.items() if proto.ablations else ():
        planned[name] = cfg("il-" + name.replace("_", "-"), open_real, n, **fields)
    if n > 1:
        init = open_real
        for k in range(1, n + 1):
            planned[f"seq:{k}"] = cfg(f"il-seq-{k}", init, k, epochs=proto.sequential_epochs)
            init = str(runs / f"il-seq-{k}" / "model.pt")
    return planned


def run_il(oseg: dict, out: str | Path, mode: str = "quick", device: str = "cpu",
           force: bool = False, protocol: Protocol | None = None) -> dict:
    """Tab. 3 / Tab. 4 (+ Tab. 5 and Fig. 7 on the nuScenes world) from an OSeg result;
    ``protocol`` replaces the one ``mode`` names."""
    world, root = oseg["world"], Path(oseg["data"])
    split = get_split(world)
    proto = (protocol or PROTOCOLS[mode]).for_world(world)
    out = Path(out)
    ck = oseg["checkpoints"]
    n = len(split.novel)
    planned = il_runs(world, root, out, proto, ck["open-real"], device)
    # all novel classes at once (Tab. 3 with n = 1, Tab. 4 with n = 4)
    paths = {"closed": ck["closed"], "upper": ck["upper"]}
    for name in (k for k in planned if not k.startswith("seq:")):
        paths[name] = str(train_or_reuse(planned[name], force))
    val, test = open_dataset(root, "val"), open_dataset(root, "test")
    table: dict[str, dict] = {}
    pseudo: dict[str, dict] = {}
    test_scans = {}  # per-scan test confusions; Tab. 5's first change starts from M_c's
    for method, path in paths.items():
        model, payload = load_checkpoint(path, split=split)
        test_scans[method] = closed_confusion(model, test, split, n, device, per_scan=True)
        table[method] = {"val": il_metrics(model, val, split, n, device),
                         "test": il_scores(test_scans[method], split, intervals=True)}
        if "pseudo_label_quality" in payload:
            pseudo[method] = payload["pseudo_label_quality"]
    result = {"world": world, **({"scene": oseg["scene"]} if "scene" in oseg else {}),
              "table": table, "pseudo_labels": pseudo,
              "share_of_upper": {m: il_share(test_scans["upper"], test_scans[m], split)
                              for m in table if m not in ("closed", "upper")},
              "checkpoints": paths}

    if n > 1:  # Tab. 5: one class per step, each from the previous model
        steps, before = [], test_scans["closed"]
        for k in range(1, n + 1):
            step_model = str(train_or_reuse(planned[f"seq:{k}"], force))
            model, payload = load_checkpoint(step_model, split=split)
            per_scan = closed_confusion(model, test, split, n, device, per_scan=True)
            steps.append({"step": k, "checkpoint": step_model,
                          "pseudo_labels": payload.get("pseudo_label_quality"),
                          "val": il_metrics(model, val, split, n, device),
                          "test": {**il_scores(per_scan, split, intervals=True),
                                   "change": il_change(before, per_scan, split)}})
            before = per_scan
        result["sequential"] = steps
        il_figures(result, oseg, out / "renders", device)
    write_json_atomic(out / f"il_{world}.json", result)
    write_bytes_atomic(out / f"il_{world}.md", il_markdown(result, split).encode())
    return result


def il_figures(result: dict, oseg: dict, figs: Path, device: str = "cpu") -> list[Path]:
    """Fig. 7 (mIoU per step) and the GT | closed | open | REAL_k strip, from checkpoints."""
    if "sequential" not in result:
        return []
    split = get_split(result["world"])
    test = open_dataset(oseg["data"], "test")
    world = result["world"]
    scene = result.get("scene", "nuScenes world")
    return [save_png(sequential_plot(result["sequential"], result["table"], split, scene),
                     figs / f"fig7_sequential_{world}.png"),
            render_strip(result, oseg, split, test, figs / f"fig1_open_world_{world}.png",
                         device)]


def sequential_plot(steps: list[dict], table: dict, split: Split,
                    scene: str = "nuScenes world") -> Figure:
    """Fig. 7: mIoU_old / mIoU_novel / mIoU after each incremental step (test split) of the
    ``scene``'s scans."""
    fig = Figure(figsize=(5.5, 3.6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = list(range(len(steps) + 1))
    rows = [table["closed"]["test"]] + [s["test"] for s in steps]
    for key, style, name in (("miou_old", "o-", "mIoU_old"), ("miou_novel", "s-", "mIoU_novel"),
                             ("miou", "^-", "mIoU (all)")):
        ax.plot(x, [r[key] for r in rows], style, label=name)
        ax.axhline(table["upper"]["test"][key], ls=":", lw=0.8,
                   color=ax.lines[-1].get_color())
    labels = ["M_c"] + [f"+{split.novel[s['step'] - 1]}" for s in steps]
    ax.set_xticks(x, labels, rotation=20, fontsize=8)
    ax.set_ylabel("% (dotted: upper bound)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"incremental steps, {scene} (test)")
    fig.tight_layout()
    return fig


def render_strip(result: dict, oseg: dict, split: Split, test, path: Path,
                 device: str = "cpu") -> Path:
    """Paper Fig. 1 / 7: GT | closed-set | open-set | after each IL step, unknown in pink."""
    scan = test[most_novel_scan(test, split)]
    gt = model_labels(scan, split, "eval", step=len(split.novel))
    m_c, _ = load_checkpoint(oseg["checkpoints"]["closed"])
    closed = predict_scan(m_c, scan, "msp", split.num_old, device)["pred"]
    val = open_dataset(oseg["data"], "val")
    labels = [gt, closed]
    titles = ["ground truth (all classes)", "closed-set M_c"]
    models = [("open-set M_o (unknown pink)", oseg["checkpoints"]["open-real"])]
    models += [(f"REAL_{s['step']}: + {split.novel[s['step'] - 1]}", s["checkpoint"])
               for s in result["sequential"]]
    for title, checkpoint in models:
        m, _ = load_checkpoint(checkpoint)
        th = pick_model_threshold(m, val, split, device)  # λ_th of each model, on val
        out = predict_scan(m, scan, "real", split.num_old, device)
        labels.append(predict_open(out["pred"], out["score"], th))
        titles.append(title)
    cam = focus_camera(scan.xyz, model_labels(scan, split, "eval") == UNKNOWN, distance=30.0)
    # a box around every novel object in view: barriers and cones are a few dozen points
    callouts = object_callouts(scan.xyz, novel_objects(scan, split), cam, 720, 480)
    fig = prediction_panels(scan.xyz, labels, titles, split, camera=cam, width=720,
                            height=480, callouts=callouts)
    return save_png(fig, path)


def il_markdown(result: dict, split: Split) -> str:
    world, table = result["world"], result["table"]
    _, scene = scans_named(result)  # a data set's run names its scans
    n = len(split.novel)
    name = {"kitti": "Tab. 3", "nuscenes": "Tab. 4"}.get(world, "IL")
    lines = [f"### {name}: incremental learning, {scene}, "
             f"{split.num_old} + {n} ({', '.join(split.novel)})", "",
             "| Method | val mIoU | val mIoU_novel | val mIoU_old | test mIoU | test mIoU_novel "
             "| test mIoU_old |", "|---|---|---|---|---|---|---|"]
    # METHOD_NAMES order, not the dict's: a result read back from its JSON has sorted keys
    for method in (m for m in METHOD_NAMES if m in table):
        row = table[method]
        cells = [with_interval(row[s], k) for s in ("val", "test")
                 for k in ("miou", "miou_novel", "miou_old")]
        lines.append(f"| {METHOD_NAMES[method]} | " + " | ".join(cells) + " |")
    if any("interval" in table[m]["test"] for m in table):
        lines += ["", "Test cells in brackets: the 95 % interval over 1,000 resamples of the "
                  "test scans (scan bootstrap), how far the split's objects let each number "
                  "move. Rows whose intervals do not overlap are ordered by this split; "
                  "overlapping ones may still be, as every row is scored on the same scans."]
    shares = {m: s for m, s in result.get("share_of_upper", {}).items() if s}
    if shares:
        lines += ["", "Test mIoU_novel as a share of the upper bound's, with its 95 % paired "
                  "interval (the ratio on each resample of the test scans): " + "; ".join(
                      f"{METHOD_NAMES[m]} {format_share(shares[m])}"
                      for m in METHOD_NAMES if m in shares)
                  + "."]
    lines += _class_set_note(table, split, "test")
    if result["pseudo_labels"]:
        lines += ["", "Pseudo labels on the training scans (share of labelled points that get a "
                  "label, and how often it is right):", ""]
        for m in (m for m in METHOD_NAMES if m in result["pseudo_labels"]):
            q = result["pseudo_labels"][m]
            lines.append(f"- {METHOD_NAMES[m]}: coverage {100 * q['coverage']:.1f} %, "
                         f"accuracy {100 * q['accuracy']:.1f} %")
    if "sequential" in result:
        classes = list(split.old + split.novel)
        lines += ["", f"### Tab. 5: one novel class per step, {scene} (test IoU per class)",
                  "", "| Method | " + " | ".join(classes) + " | mIoU | mIoU_novel | mIoU_old |",
                  "|---|" + "---|" * (len(classes) + 3)]
        rows = [("Upper bound", table["upper"]["test"]), ("Closed-set", table["closed"]["test"])]
        rows += [(f"REAL_{s['step']}", s["test"]) for s in result["sequential"]]
        for label, r in rows:
            cells = ["–" if r["iou"].get(c) is None else f"{r['iou'][c]:.1f}" for c in classes]
            cells += [f"{r['miou']:.1f}", f"{r['miou_novel']:.1f}", f"{r['miou_old']:.1f}"]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        steps = result["sequential"]
        if all("val" in s for s in steps):  # the split design choices are made on
            per_step = {k: " / ".join(f"{s['val'][k]:.1f}" for s in steps)
                        for k in ("miou", "miou_novel", "miou_old")}
            lines += ["", "The same steps on the val split (where design choices are made): "
                      f"mIoU {per_step['miou']}, mIoU_novel {per_step['miou_novel']}, "
                      f"mIoU_old {per_step['miou_old']}."]
        if all("change" in s["test"] for s in steps):
            lines += ["", "Test mIoU change at each step, from the row above (REAL_1 from the "
                      "closed-set row), with its 95 % paired scan-bootstrap interval (both "
                      "models on each resample of the test scans): " + "; ".join(
                          f"REAL_{s['step']} {format_change(s['test']['change'])}"
                          for s in steps) + "."]
        quality = [(s["step"], s.get("pseudo_labels")) for s in steps]
        if all(q for _, q in quality):
            lines += ["", "Pseudo labels of each step (from the previous model, on the training "
                      "scans): " + "; ".join(
                          f"step {k}: coverage {100 * q['coverage']:.1f} %, accuracy "
                          f"{100 * q['accuracy']:.1f} %" for k, q in quality)]
    return "\n".join(lines) + "\n"


def _class_set_note(table: dict, split: Split, name: str) -> list[str]:
    """A line when the rows' mIoU_old average different old classes: a class without a point
    in the split scores 0 in the rows that predict it and is left out of the others (the mIoU
    rule), so the line also gives every row's mean over the classes all rows score."""
    rows = {m: table[m][name]["iou"] for m in METHOD_NAMES if m in table}
    scored = {c: [m for m, iou in rows.items() if iou.get(c) is not None] for c in split.old}
    partly = [c for c, ms in scored.items() if 0 < len(ms) < len(rows)]
    if not partly:
        return []
    shared = [c for c, ms in scored.items() if len(ms) == len(rows)]
    counting = sorted({m for c in partly for m in scored[c]}, key=list(rows).index)
    means = "; ".join(f"{METHOD_NAMES[m]} {sum(iou[c] for c in shared) / len(shared):.1f}"
                      for m, iou in rows.items())
    return ["", f"{', '.join(partly)}: no {name} point. The rows that predict it "
            f"({', '.join(METHOD_NAMES[m] for m in counting)}) count it at IoU 0 in mIoU_old, "
            "the other rows leave it out (docs/decisions.md, \"mIoU_old over the classes a "
            f"split holds\"). {name.capitalize()} mIoU_old over the {len(shared)} old classes "
            f"every row scores: {means}."]
