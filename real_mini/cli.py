"""``real-mini``: the command line. Each command calls one library function.

Errors caused by input print one line naming the file or field and exit with
status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from real_mini.errors import ConfigError, RealMiniError


def _generate(a: argparse.Namespace) -> None:
    from real_mini.data.generate import generate_world

    root = generate_world(a.world, a.out, {"train": a.train, "val": a.val, "test": a.test},
                          seed=a.seed, force=a.force)
    print(f"world {a.world} ready in {root}")


def _stats(a: argparse.Namespace) -> None:
    from real_mini.data.dataset import open_dataset
    from real_mini.data.realism import (
        class_profile_table,
        class_profiles,
        load_real_scans,
        realism_table,
        scan_stats,
    )

    data = open_dataset(a.data, a.split)
    scans = [data[i] for i in range(min(a.scans, len(data)))]
    if a.real_split:  # a split of a data set root with an index (realmini_index.json)
        if not a.real:
            raise ConfigError("--real-split needs --real ROOT")
        real_data = open_dataset(a.real, a.real_split)
        real = [real_data[i] for i in range(len(real_data))]
    else:
        real = load_real_scans(Path(a.real) if a.real else None)
    if not real:
        print("(no real scans found: pass --real DIR with a SemanticKITTI root)", file=sys.stderr)
    if a.per_class:
        table = class_profile_table(class_profiles(scans, data.taxonomy),
                                    class_profiles(real, data.taxonomy))
    else:
        table = realism_table([scan_stats(s, data.taxonomy) for s in scans],
                              [scan_stats(s, data.taxonomy) for s in real])
    print(table)
    if a.out:
        from real_mini.data.formats import write_bytes_atomic

        write_bytes_atomic(a.out, table.encode())


def _index(a: argparse.Namespace) -> None:
    from real_mini.data.dataset import open_dataset, parse_splits, write_kitti_index

    if a.splits:
        path = write_kitti_index(a.root, parse_splits(a.splits), force=a.force)
        print(f"wrote {path}")
    for name in ("train", "val", "test"):
        try:
            data = open_dataset(a.root, name)
        except RealMiniError as e:
            print(f"{name}: {e}")
            continue
        seqs = sorted({n.split("/")[0] for n in data.names()}) \
            if data.format == "semantickitti" else []
        where = f" (sequence{'s' * (len(seqs) > 1)} {', '.join(seqs)})" if seqs else ""
        print(f"{name}: {len(data)} scan{'s' * (len(data) != 1)}{where}")


def _render(a: argparse.Namespace) -> None:
    from real_mini.data.formats import read_nuscenes_points, read_semantickitti
    from real_mini.data.scan import Scan
    from real_mini.data.taxonomy import NUSCENES, SEMANTIC_KITTI
    from real_mini.rendering import Camera, render_scan, save_png

    out = Path(a.out)
    if out.exists() and not a.force:
        raise ConfigError(f"{out} exists; pass --force to overwrite it")
    src = Path(a.scan)
    if src.name.endswith(".pcd.bin"):
        points, ring = read_nuscenes_points(src)
        scan, taxonomy = Scan(points, ring=ring, name=src.name), NUSCENES
        color = "height" if a.color == "label" else a.color
    else:
        scan, taxonomy = read_semantickitti(src), SEMANTIC_KITTI
        color = a.color if (scan.semantic is not None or a.color != "label") else "height"
    if a.camera == "birdseye":
        cam = Camera.birdseye(scan.xyz, aspect=a.width / a.height)
    elif a.camera == "orbit":
        cam = Camera.orbit(a.azimuth, a.elevation, a.distance)
    else:
        cam = Camera.chase()
    img = render_scan(scan, taxonomy, color, cam, a.width, a.height, a.point_size)
    save_png(img, out)
    from real_mini.rendering import backend

    print(f"rendered {len(scan)} points ({color}, {a.camera}, {backend()}) to {out}")


def _train(a: argparse.Namespace) -> None:
    from real_mini.training.trainer import TrainConfig, train

    base = json.loads(Path(a.config).read_text()) if a.config else {}
    flags = {k: v for k, v in vars(a).items() if k in TrainConfig.flags()
             and v is not None}
    for switch in ("resume", "keep_epochs"):  # unset: a --config file's value stands
        if not getattr(a, switch):
            flags.pop(switch, None)
    cfg = TrainConfig.from_dict({**base, **flags})
    path = train(cfg)
    print(f"{cfg.stage} model written to {path}")


def _evaluate(a: argparse.Namespace) -> None:
    from real_mini.evaluation.report import evaluate_il, evaluate_oseg

    if a.incremental:
        if a.open:
            raise ConfigError("--open scores Tab. 1; with --incremental pass IL checkpoints, "
                              "M_c (--closed) and the upper bound (--upper)")
        checkpoints = [*filter(None, [a.closed]), *a.incremental, *filter(None, [a.upper])]
        evaluate_il(a.data, a.world, a.out, checkpoints, a.max_scans, a.device, a.force)
        print(Path(a.out, "il_table.md").read_text())
        print(f"(every number in {Path(a.out, 'il_metrics.json')})")
        return
    if not a.closed:
        raise ConfigError("evaluate needs --closed CHECKPOINT (OSeg) or --incremental CKPT...")

    result = evaluate_oseg(
        data=a.data, world=a.world, out=a.out, closed=a.closed, open_=a.open, upper=a.upper,
        max_scans=a.max_scans, device=a.device, force=a.force,
    )
    print(result["markdown"])


def _reproduce(a: argparse.Namespace) -> None:
    from real_mini.experiments.reproduce import reproduce

    summary = reproduce(out=a.out, mode="full" if a.full else "quick", worlds=a.worlds,
                        data=a.data, format=a.format, device=a.device, force=a.force,
                        ship_to=a.ship, jobs=a.jobs)
    print(summary)


def _real(a: argparse.Namespace) -> None:
    from real_mini.experiments.real import run_real

    result = run_real(a.data, a.out, world_closed=a.world_closed or None, device=a.device,
                      force=a.force, curve=not a.no_curve)
    print(Path(a.out, "real.md").read_text())
    print(f"(tables in {Path(a.out, 'real.md')}, every number in {Path(a.out, 'real.json')}; "
          f"{sum(result['timings_s'].values())} s)")


def _ship(a: argparse.Namespace) -> None:
    from real_mini.experiments.ship import ship_results

    for world in ship_results(a.results, a.out, force=a.force):
        print(f"shipped the {world} models to {a.out}")


def _figures(a: argparse.Namespace) -> None:
    from real_mini.experiments.figures import experiment_figures, foundation_figures
    from real_mini.rendering import backend

    paths = foundation_figures(a.out, seed=a.seed)
    if a.results:
        if not Path(a.results).is_dir():
            raise ConfigError(f"{a.results}: no such folder; run `real-mini reproduce` first")
        paths += experiment_figures(a.results, a.out)
    for path in paths:
        print(f"wrote {path}")
    print(f"renderer: {backend()}")


def _bench(a: argparse.Namespace) -> None:
    from real_mini.bench import run_benchmarks

    r = run_benchmarks(out=a.out, quick=a.quick, plot=a.plot or None,
                       only=tuple(a.only) if a.only else None)
    print(r["markdown"])
    print(f"wrote {Path(a.out) / 'bench.json'} and {Path(a.out) / 'bench.md'}")


def build_parser() -> argparse.ArgumentParser:
    from real_mini.bench.measure import CASES
    from real_mini.data.worlds import WORLDS

    worlds = list(WORLDS)
    formats = sorted({w.format for w in WORLDS.values()})
    p = argparse.ArgumentParser(prog="real-mini", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("generate", help="generate a synthetic world in a real data format")
    g.add_argument("--world", choices=worlds, default="kitti")
    g.add_argument("--out", required=True)
    g.add_argument("--scans", type=int, default=None, help="train scans (val/test: --val/--test)")
    g.add_argument("--train", type=int, default=40)
    g.add_argument("--val", type=int, default=8)
    g.add_argument("--test", type=int, default=12)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--force", action="store_true",
                   help="overwrite a world of other settings, or generate into a folder "
                   "without a world index (an interrupted generation)")
    g.set_defaults(func=_generate)

    s = sub.add_parser("stats", help="realism report: synthetic scans vs real SemanticKITTI")
    s.add_argument("--data", required=True)
    s.add_argument("--split", default="train")
    s.add_argument("--scans", type=int, default=10)
    s.add_argument("--real", default=None, help="SemanticKITTI root (default: shared/real_scans)")
    s.add_argument("--real-split", default=None,
                   help="read this split of --real (a root with a realmini_index.json) "
                        "instead of every scan below it")
    s.add_argument("--per-class", action="store_true",
                   help="per-class range, height, remission and points per object instead "
                        "of the marginal statistics")
    s.add_argument("--out", default=None, help="also write the Markdown table here")
    s.set_defaults(func=_stats)

    i = sub.add_parser("index", help="show the train / val / test splits of a data root, or "
                       "write a SemanticKITTI root's splits (--splits)")
    i.add_argument("root", help="a SemanticKITTI (sequences/) or nuScenes root, or a world")
    i.add_argument("--splits", nargs="+", metavar="NAME=SEQS",
                   help="sequences of each split, e.g. train=00-07,09-10 val=08 (test: val's "
                   "unless given); writes ROOT/realmini_index.json, which every command reads")
    i.add_argument("--force", action="store_true", help="replace an existing realmini_index.json")
    i.set_defaults(func=_index)

    r = sub.add_parser("render", help="render a .bin / .pcd.bin scan to PNG, headless")
    r.add_argument("scan")
    r.add_argument("--out", required=True)
    r.add_argument("--camera", choices=("chase", "birdseye", "orbit"), default="chase")
    r.add_argument("--azimuth", type=float, default=200.0)
    r.add_argument("--elevation", type=float, default=35.0)
    r.add_argument("--distance", type=float, default=40.0)
    r.add_argument("--color", choices=("label", "remission", "height", "range"), default="label")
    r.add_argument("--width", type=int, default=1280)
    r.add_argument("--height", type=int, default=720)
    r.add_argument("--point-size", type=float, default=2.0)
    r.add_argument("--force", action="store_true")
    r.set_defaults(func=_render)

    t = sub.add_parser("train", help="train one stage: closed | open | upper | incremental")
    t.add_argument("--stage", required=True, choices=("closed", "open", "upper", "incremental"))
    t.add_argument("--data", required=True, help="world or data set root")
    t.add_argument("--out", required=True, help="run folder for checkpoints")
    t.add_argument("--world", choices=worlds, help="class split (default kitti)")
    t.add_argument("--init", help="checkpoint to start from (M_c for open, M_o for incremental; "
                   "for closed a closed-set model to fine-tune, e.g. a world's M_c on real scans)")
    t.add_argument("--config", help="JSON file of TrainConfig fields; flags override it")
    t.add_argument("--epochs", type=int)
    t.add_argument("--lr", type=float)
    t.add_argument("--batch-size", dest="batch_size", type=int)
    t.add_argument("--max-scans", dest="max_scans", type=int)
    t.add_argument("--r", dest="num_redundant", type=int, help="redundancy classifiers")
    t.add_argument("--lambda-cal", dest="lambda_cal", type=float)
    t.add_argument("--lambda-syn", dest="lambda_syn", type=float)
    t.add_argument("--p-syn", dest="p_syn", type=float)
    t.add_argument("--synthesis", choices=("plain", "ground", "none"))
    t.add_argument("--lovasz", type=float,
                   help="weight of a Lovász-softmax term added to the stage's loss (default 0; "
                   "the full protocol uses 1 in every stage)")
    t.add_argument("--seed", type=int)
    t.add_argument("--device")
    t.add_argument("--threads", type=int)
    t.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    t.add_argument("--keep-epochs", dest="keep_epochs", action="store_true",
                   help="also keep each epoch's checkpoint (<out>/epoch_NN.pt)")
    t.add_argument("--step", type=int, help="incremental: novel classes known after the step")
    t.add_argument("--method", choices=("real", "finetune", "feature", "lwf"),
                   help="incremental: REAL (pseudo labels) or a baseline")
    t.add_argument("--pseudo-threshold", dest="pseudo_threshold", type=float,
                   help="incremental: keep pseudo labels with confidence >= this")
    def switch(flag: str, dest: str, text: str) -> None:  # --x / --no-x; None: the default
        t.add_argument(flag, dest=dest, action=argparse.BooleanOptionalAction, default=None,
                       help=text)

    switch("--unknown-filter", "pseudo_unknown_filter",
           "incremental: no pseudo label where the teacher flags unknown (Eq. 10; default off)")
    switch("--calibrate-il-teacher", "calibrate_il_teacher",
           "incremental: the val-fitted offsets when the teacher is itself an IL model "
           "(from the second step on; default on)")
    switch("--syn-at-last-step", "syn_at_last_step",
           "incremental: keep L_syn at the step that leaves no novel class unknown "
           "(default off)")
    switch("--freeze-bn", "freeze_bn",
           "open/incremental: keep the init model's BatchNorm statistics (default on)")
    switch("--precise-bn", "precise_bn",
           "closed/upper: recompute the BatchNorm statistics over the train split at the end "
           "(default on)")
    t.add_argument("--lwf-temperature", dest="lwf_temperature", type=float)
    t.add_argument("--lwf-weight", dest="lwf_weight", type=float)
    t.set_defaults(func=_train)

    e = sub.add_parser("evaluate", help="Tab. 1 metrics of checkpoints: JSON + Markdown")
    e.add_argument("--data", required=True)
    e.add_argument("--world", choices=worlds, default="kitti")
    e.add_argument("--closed", help="M_c checkpoint (closed, MSP, ...)")
    e.add_argument("--incremental", nargs="+", metavar="CKPT", help="IL checkpoints (intervals)")
    e.add_argument("--open", help="M_o checkpoint (REAL)")
    e.add_argument("--upper", help="upper-bound checkpoint (--incremental: their novel shares)")
    e.add_argument("--out", required=True, help="folder for metrics.json, intervals.json, "
                   "table1.md (il_metrics.json, il_table.md with --incremental)")
    e.add_argument("--max-scans", dest="max_scans", type=int)
    e.add_argument("--device", default="cpu")
    e.add_argument("--force", action="store_true")
    e.set_defaults(func=_evaluate)

    f = sub.add_parser("figures", help="regenerate the figures of renders/ (headless)")
    f.add_argument("--out", default="renders")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--results", help="a `reproduce` output folder: also redraw its figures")
    f.set_defaults(func=_figures)

    s = sub.add_parser("ship", help="copy the models of a `reproduce` folder into the "
                       "course's checkpoints (half precision, with check metrics)")
    s.add_argument("--results", required=True,
                   help="a `real-mini reproduce` (or `real-mini real`) output folder")
    s.add_argument("--out", default="data_samples/checkpoints")
    s.add_argument("--force", action="store_true", help="replace models already shipped there")
    s.set_defaults(func=_ship)

    q = sub.add_parser("reproduce", help="train, evaluate and draw every experiment table")
    q.add_argument("--out", default="results", help="output folder (runs, tables, renders)")
    mode = q.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="reduced run, minutes (default)")
    mode.add_argument("--full", action="store_true", help="the full protocol (hours on a CPU)")
    q.add_argument("--worlds", nargs="+", default=worlds, choices=worlds)
    q.add_argument("--data", help="a real data set root instead of the synthetic world")
    q.add_argument("--format", choices=formats)
    q.add_argument("--device", default="cpu")
    q.add_argument("--force", action="store_true", help="retrain runs whose config changed")
    q.add_argument("--jobs", type=int,
                   help="runs side by side. --quick: 2 by default, every run at 1 thread, so "
                        "its numbers are the same at any --jobs. --full: 1 by default, at the "
                        "machine's threads; more share the cores out and change its numbers")
    q.add_argument("--ship", metavar="DIR",
                   help="also ship M_c, M_o, the upper bound and the REAL IL models of each "
                   "world here (half precision) with their check metrics")
    q.set_defaults(func=_reproduce)

    r = sub.add_parser("real", help="REAL on a real SemanticKITTI root: Tab. 1 on its val "
                       "split, the zero-shot transfer of a world's M_c, world pretraining vs "
                       "from scratch over the number of real scans")
    r.add_argument("--data", required=True, help="a SemanticKITTI root (sequences/, optionally "
                   "a realmini_index.json naming the splits)")
    r.add_argument("--out", default="results/real", help="output folder (runs, tables, renders)")
    r.add_argument("--world-closed", dest="world_closed",
                   default="data_samples/checkpoints/kitti_closed.pt",
                   help="M_c of the KITTI world: M_c starts from it, and its zero-shot transfer "
                   "is measured ('' for neither: M_c from scratch)")
    r.add_argument("--no-curve", dest="no_curve", action="store_true",
                   help="skip the learning curve over the number of real scans (8 trainings)")
    r.add_argument("--device", default="cpu")
    r.add_argument("--force", action="store_true", help="retrain runs whose inputs changed")
    r.set_defaults(func=_real)

    b = sub.add_parser("bench", help="measure speed and memory against the budgets")
    b.add_argument("--out", default="benchmarks/results", help="folder for bench.json / .md")
    b.add_argument("--quick", action="store_true", help="fewer repeats (about two minutes)")
    b.add_argument("--plot", default="renders/bench_scaling.png",
                   help="scaling plot PNG ('' for none); the learning curve goes beside it "
                        "(bench_learning.png)")
    b.add_argument("--only", nargs="+", choices=CASES,
                   help="measure only these (learning: about 40 min, --quick: 5 min)")
    b.set_defaults(func=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "scans", None) is not None and args.command == "generate":
        args.train = args.scans
    try:
        args.func(args)
    except RealMiniError as e:
        if args.debug:
            raise
        notes = "".join(f" {n}" for n in getattr(e, "__notes__", []))
        print(f"real-mini: error: {e}{notes}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("real-mini: interrupted (checkpoints so far are intact; use --resume)",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
