"""The OSeg experiments of the paper on our benchmark: Tab. 1, Tab. 2, Fig. 3, the Fig. 5
renders, the Fig. 6 sweeps, and the plain vs ground-aware synthesis ablation.

Every model is trained through :func:`real_mini.training.trainer.train` into
``<out>/runs/<world>/<name>/`` and reused when a finished run with the same
config is already there, so a second call only evaluates. Thresholds λ_th come
from the val split; every reported number is measured on the test split.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from real_mini.data.dataset import open_dataset
from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import UNKNOWN, Split, get_split
from real_mini.errors import ConfigError, ResumeMismatch
from real_mini.evaluation.evaluate import (
    collect_methods,
    evaluate_methods,
    per_class_report,
)
from real_mini.evaluation.intervals import table1_intervals
from real_mini.evaluation.scores import SCORES, names_for
from real_mini.experiments.comparison import (
    render_comparison,
    render_score_ranks,
    typical_scan_of,
)
from real_mini.experiments.oseg_tables import oseg_markdown, seed_rows
from real_mini.model.network import load_checkpoint
from real_mini.progress import tqdm
from real_mini.rendering.figures import save_png
from real_mini.rendering.plots import pr_roc_curves, score_histograms, sweep_plot
from real_mini.training import runs
from real_mini.training.trainer import TrainConfig, train


@dataclass
class Protocol:
    """How much data and training one world gets (quick: minutes; full: the real run)."""

    sizes: dict[str, int]
    closed_epochs: int
    open_epochs: int
    upper_epochs: int
    sweeps: dict[str, list[float]] = field(default_factory=dict)  # Fig. 6: KITTI world only
    ablations: bool = True
    # further training seeds of the recipe's M_o (the first is ``seed``): REAL's seed spread
    # beside Tab. 1, and Fig. 6's noise level where the world has sweeps
    recipe_seeds: tuple[int, ...] = ()
    il_epochs: int = 4
    # epochs of each step of the one-class-per-step chains, Tab. 5 and the open-world loop
    # (each step from the last one's model); None: il_epochs. At 3 the quick nuScenes
    # world's Tab. 5 fell after its second and third steps (docs/decisions.md, "quick
    # protocol, sequential IL epochs")
    il_sequential_epochs: int | None = None
    il_rc_lr_scale: float = 1.0  # TrainConfig.rc_lr_scale of REAL's IL steps
    # λ_syn of REAL's IL steps (Eq. 11's L_syn on the classes still unknown; the last step has
    # none): the quick protocol's short steps forget less with a lighter one (docs/decisions.md,
    # "L_syn in the quick protocol's IL steps")
    il_lambda_syn: float = 1.0
    # weight of the Lovász-softmax term in every stage: fine-tuning M_c without the loss
    # it learned with undid its small classes (docs/decisions.md, "Lovász in fine-tuning")
    lovasz: float = 0.0
    # M_o's recipe per world where it differs from the paper's (TrainConfig fields of the open
    # stage only: λ_syn, λ_cal, p_syn, synthesis, rc_lr_scale): picked on val as the highest
    # val AUROC whose val mIoU_old stays within the protocol's goal of M_c's, 1 point in the
    # full protocol and 3 in the quick one (docs/decisions.md, "OSeg recipe per world")
    recipe: dict[str, dict] = field(default_factory=dict)
    # the upper bound of Tab. 1: left out where the train scans hold no novel point
    upper: bool = True
    # the open-world loop's discovery: λ_th flagging this share of the val unknowns (None:
    # best val F1, as Eq. 10's λ_th) and DBSCAN's least points per object; the quick
    # protocol flags for recall, the annotator rejects the false objects (docs/decisions.md,
    # "discovery in the open-world loop")
    discovery_tpr: float | None = None
    discovery_min_points: int = 15
    batch_size: int = 1
    seed: int = 0
    # reproduce's tasks side by side (``--jobs``), and the torch threads of each: fixed, so
    # the numbers are the same at any --jobs; None: the machine's cores shared out among the
    # jobs (the numbers then depend on --jobs)
    jobs: int = 1
    threads: int | None = None
    # Protocol fields of one world where they differ from the rest (the quick protocol's
    # nuScenes world trains M_c, the upper bound and M_o longer: its scans cost a third of
    # a KITTI-world scan's step; docs/decisions.md, "quick protocol, nuScenes-world epochs")
    per_world: dict[str, dict] = field(default_factory=dict)

    @property
    def sequential_epochs(self) -> int:
        """Epochs of each step of Tab. 5 and of the open-world loop."""
        return self.il_sequential_epochs or self.il_epochs

    def for_world(self, world: str) -> Protocol:
        """This protocol with ``world``'s own fields of :attr:`per_world` applied, and no
        :attr:`per_world` left: a field replaced on the result holds in every stage, which
        calls :meth:`for_world` again."""
        return dataclasses.replace(self, **self.per_world.get(world, {}), per_world={})


SWEEPS = {"lambda_syn": [0.25, 1.0, 4.0], "lambda_cal": [0.01, 0.1, 0.5],
          "num_redundant": [1, 3, 5]}
#: the paper's defaults (Sec. 5.2).
DEFAULTS = {"lambda_syn": 1.0, "lambda_cal": 0.1, "num_redundant": 3}
PROTOCOLS = {
    # 24 test scans: enough novel objects to order the IL rows (docs/decisions.md, "splits")
    "quick": Protocol({"train": 24, "val": 6, "test": 24}, 10, 3, 10, ablations=False,
                      il_epochs=3, il_rc_lr_scale=30.0, il_lambda_syn=0.1,
                      # the nuScenes world's M_o: its RCs at 10x the rate, for 10 epochs
                      # (docs/decisions.md, "quick protocol, nuScenes-world M_o")
                      recipe={"kitti": {"lambda_syn": 0.5},
                              "nuscenes": {"synthesis": "ground", "rc_lr_scale": 10.0}},
                      discovery_tpr=0.7, discovery_min_points=3,
                      # two tasks side by side at one thread each: 29 % less wall time than
                      # one after the other at two (docs/decisions.md, "quick protocol, jobs")
                      jobs=2, threads=1,
                      # the KITTI world's Tab. 3 step 4 epochs (docs/decisions.md, "quick
                      # protocol, KITTI-world IL epochs")
                      per_world={"kitti": {"il_epochs": 4},
                                 "nuscenes": {"closed_epochs": 30, "upper_epochs": 30,
                                              "open_epochs": 10, "il_sequential_epochs": 6}}),
    # why these epochs, split sizes and Lovász everywhere: docs/decisions.md ("more train
    # scans and steps for M_c", "full protocol, M_c epochs", "IL schedule", "Lovász in the
    # fine-tuning stages"); the train scans do not depend on the val / test counts, so the
    # trained models do not either
    "full": Protocol({"train": 480, "val": 40, "test": 48}, 24, 4, 24, sweeps=SWEEPS,
                     # REAL's IL steps train their RCs at 30x the rate, as the quick protocol's,
                     # in two epochs, four on the nuScenes world (docs/decisions.md, "full protocol,
                     # IL RC rate")
                     recipe_seeds=(1, 2), il_epochs=2, il_rc_lr_scale=30.0, lovasz=1.0,
                     recipe={"kitti": {"lambda_syn": 3.0, "lambda_cal": 0.01,
                                       "synthesis": "ground"},
                             "nuscenes": {"synthesis": "ground", "p_syn": 0.8}},
                     # two tasks side by side at one thread each, as the quick protocol: 1.6x
                     # the scans per second of one task at two threads (docs/decisions.md,
                     # "full protocol, jobs")
                     jobs=2, threads=1,
                     # one seed on the nuScenes world: it has no sweep whose noise the seeds
                     # would measure, and its REAL margin (AUPR 17.5 against 4.4) is far
                     # above a seed's
                     # and four IL epochs there: at two, REAL's val mIoU_novel was 78 % of the
                     # upper bound's, at four 86 % (docs/decisions.md, "full protocol, IL RC rate")
                     per_world={"nuscenes": {"recipe_seeds": (), "il_epochs": 4}}),
}


def train_or_reuse(cfg: TrainConfig, force: bool = False) -> Path:
    """Train ``cfg`` unless a finished run with the same run key (:mod:`~real_mini.training.runs`)
    is in ``cfg.out``; resume a stopped one. A finished run of other inputs is retrained with
    ``force``, and otherwise refused with the inputs that changed."""
    out = Path(cfg.out)
    if (out / "model.pt").exists():
        diff = runs.differences(runs.saved_inputs(out), cfg)
        if not diff:
            return out / "model.pt"
        if not force:
            raise ConfigError(f"{out} holds a run of other inputs ({'; '.join(diff)}); "
                              "pass --force to retrain it")
        shutil.rmtree(out)
    elif (out / "last.pt").exists():
        try:
            return train(cfg.updated(resume=True))
        except ResumeMismatch:
            if not force:
                raise
            shutil.rmtree(out)  # an interrupted run of other inputs: start over
    return train(cfg)


def _subsample(c, n: int = 200_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    idx = np.random.default_rng(seed).permutation(len(c.score))[:n]
    return c.target[idx] == UNKNOWN, c.score[idx]


def num_redundant_for(split: Split) -> int:
    """RCs of M_o: the paper's 3, but at least one per novel class + one that stays unknown,
    so the sequential IL of Tab. 5 can promote one RC per step (Eq. 3)."""
    return max(DEFAULTS["num_redundant"], len(split.novel) + 1)


def oseg_variants(world: str, proto: Protocol) -> tuple[dict[str, dict], dict]:
    """The sweep and ablation variants of M_o by name, and the recipe they vary (the centre)."""
    split = get_split(world)
    centre = {**DEFAULTS, "num_redundant": num_redundant_for(split), "synthesis": "plain",
              **proto.recipe.get(world, {})}
    sweeps = proto.sweeps if world == "kitti" else {}
    variants_of: dict[str, dict] = {}
    if proto.ablations:  # L_cal alone synthesizes nothing: no λ_syn, no p_syn
        variants_of["lcal_only"] = {**centre, "synthesis": "none",
                                    "lambda_syn": DEFAULTS["lambda_syn"], "p_syn": None}
        for synthesis in ("plain", "ground"):
            variants_of[synthesis] = {**centre, "synthesis": synthesis}
    for param, values in sweeps.items():
        for v in sorted({*values, centre[param]}):  # the recipe's own value is a point too
            variants_of[f"{param}={v:g}"] = {
                **centre, param: int(v) if param == "num_redundant" else v}
    return variants_of, centre


def oseg_runs(world: str, root: str | Path, out: str | Path, proto: Protocol,
              device: str = "cpu", closed_init: str | None = None) -> dict[str, TrainConfig]:
    """Every training run of :func:`run_oseg`, in the order it trains them: ``closed`` (M_c),
    ``upper``, ``open:<variant>`` (M_o is ``open:real``, then the sweeps and ablations) and
    ``seed:<s>`` (the recipe's further seeds). Each trains into ``<out>/runs/<world>/``, and
    every open run starts from ``closed/model.pt``."""
    runs = Path(out) / "runs" / world

    def cfg(name: str, stage: str, epochs: int, **kw) -> TrainConfig:
        return TrainConfig.from_dict({
            "stage": stage, "data": str(root), "out": str(runs / name), "world": world,
            "epochs": epochs, "batch_size": proto.batch_size, "seed": proto.seed,
            "device": device, "threads": proto.threads, "lovasz": proto.lovasz, **kw})

    planned = {"closed": cfg("closed", "closed", proto.closed_epochs, init=closed_init)}
    if proto.upper:
        planned["upper"] = cfg("upper", "upper", proto.upper_epochs)
    closed = str(runs / "closed" / "model.pt")
    variants_of, centre = oseg_variants(world, proto)
    open_runs = {"real": centre} | {k: v for k, v in variants_of.items() if v != centre}
    for name, kw in open_runs.items():
        planned[f"open:{name}"] = cfg("open-" + name.replace("=", "-"), "open",
                                      proto.open_epochs, init=closed, **kw)
    # REAL's seed noise: the recipe's M_o again with further seeds (seeding every sweep
    # point would cost 2 x 8 more M_o runs; docs/decisions.md, "Fig. 6's seed spread")
    for s in proto.recipe_seeds:
        planned[f"seed:{s}"] = cfg(f"open-real-seed{s}", "open", proto.open_epochs,
                                   init=closed, **{**centre, "seed": s})
    return planned


def run_oseg(
    world: str, out: str | Path, mode: str = "quick", data: str | None = None,
    device: str = "cpu", force: bool = False, log=print, protocol: Protocol | None = None,
    closed_init: str | None = None,
) -> dict:
    """All OSeg experiments of one world; returns every number and writes tables/figures.

    ``protocol`` replaces the one ``mode`` names (``mode`` then only labels the result);
    ``closed_init`` warm-starts M_c from a closed-set checkpoint (world pretraining).
    """
    if protocol is None and mode not in PROTOCOLS:
        raise ConfigError(f"mode {mode!r} unknown; use quick or full")
    proto = (protocol or PROTOCOLS[mode]).for_world(world)
    out = Path(out)
    split = get_split(world)
    timings: dict[str, float] = {}
    t0 = time.time()
    root = Path(data) if data else generate_world(world, out / "worlds" / world, proto.sizes,
                                                  seed=proto.seed, force=force)
    timings["data"] = time.time() - t0
    planned = oseg_runs(world, root, out, proto, device, closed_init)
    t0 = time.time()
    closed = train_or_reuse(planned["closed"], force)
    timings["train closed"] = time.time() - t0
    upper = None
    if "upper" in planned:
        t0 = time.time()
        upper = train_or_reuse(planned["upper"], force)
        timings["train upper"] = time.time() - t0
    variants_of, centre = oseg_variants(world, proto)
    # a variant equal to the recipe is the "real" run itself
    aliases = [k for k, v in variants_of.items() if v == centre]
    t0 = time.time()
    opens = [k for k in planned if k.startswith("open:")]
    open_ckpts = {}
    for key in tqdm(opens, desc=f"{world} OSeg runs", leave=False):
        open_ckpts[key.removeprefix("open:")] = train_or_reuse(planned[key], force)
    timings["train open"] = time.time() - t0
    t0 = time.time()
    seeded = {s: train_or_reuse(planned[f"seed:{s}"], force) for s in proto.recipe_seeds}
    if seeded:
        timings["train open, further seeds"] = time.time() - t0

    t0 = time.time()
    val, test = open_dataset(root, "val"), open_dataset(root, "test")
    rows, collected = {}, {}
    for kind, path in (("closed", closed), ("upper", upper)):
        if path is None:
            continue
        model, _ = load_checkpoint(path, split=split, stage=kind)
        for method, (row, c) in evaluate_methods(model, val, test, split, names_for(kind),
                                                 device).items():
            rows[method], collected[method] = row, c
    variants = {}
    for name, path in open_ckpts.items():  # the REAL variants: sweeps and ablations
        model, _ = load_checkpoint(path, split=split, stage="open")
        for method, (row, c) in evaluate_methods(model, val, test, split, names_for("open"),
                                                 device).items():
            if method == "real":
                variants[name] = row
            if name == "real":
                rows[method], collected[method] = row, c
    for name in aliases:
        variants[name] = variants["real"]
    intervals = table1_intervals(rows, collected, split)
    timings["evaluate"] = time.time() - t0
    t0 = time.time()
    recipe_seeds: dict[str, dict] = {}
    for s, path in seeded.items():
        model, _ = load_checkpoint(path, split=split, stage="open")
        recipe_seeds[str(s)] = evaluate_methods(model, val, test, split, ["real"],
                                                device)["real"][0]
    # a sweep point at the recipe's value is the recipe's own run, its seeds included
    variant_seeds = {name: recipe_seeds for name in ("real", *aliases)
                     if name == "real" or "=" in name} if recipe_seeds else {}
    if seeded:
        timings["evaluate, further seeds"] = time.time() - t0

    result = {"world": world, "mode": mode, "data": str(root), "seed": proto.seed, "table1": rows,
              "table1_intervals": intervals,
              "per_class": per_class_report(collected, split),
              "checkpoints": {"closed": str(closed), **({"upper": str(upper)} if upper else {}),
                              **{f"open-{k}": str(v) for k, v in open_ckpts.items()}},
              "variants": variants,
              **({"variant_seeds": variant_seeds} if variant_seeds else {})}
    if data:  # the tables name the data set's scans, and its val split where test is val
        result |= {"scene": f"{root.resolve().name} scans",
                   "split_name": "val" if set(test.names()) == set(val.names()) else "test"}
    t0 = time.time()
    oseg_figures(result, out / "renders", device, collected)
    timings["figures"] = time.time() - t0
    result["timings_s"] = {k: round(v, 1) for k, v in timings.items()}
    write_json_atomic(out / f"oseg_{world}.json", result)
    write_bytes_atomic(out / f"oseg_{world}.md", oseg_markdown(result).encode())
    return result


def oseg_figures(result: dict, figs: Path, device: str = "cpu",
                 collected: dict | None = None) -> list[Path]:
    """Fig. 3, PR / ROC, Fig. 5 (renders) and Fig. 6 (sweeps) of one world, from its result
    and checkpoints.

    ``collected`` (test-split scores per method) is recomputed when not given,
    so ``real-mini figures --results DIR`` redraws everything from checkpoints.
    """
    world, ck = result["world"], result["checkpoints"]
    split = get_split(world)
    test = open_dataset(result["data"], "test")
    paths = {"closed": ck["closed"], "open": ck["open-real"], "upper": ck.get("upper")}
    m_c, _ = load_checkpoint(ck["closed"], split=split)
    m_o, _ = load_checkpoint(ck["open-real"], split=split)
    # the baselines and REAL, then the upper bound as the reference curve
    scored = sorted((m for m, s in SCORES.items() if s.has_score and paths[s.model]),
                    key=lambda m: SCORES[m].model == "upper")
    if collected is None:  # one pass per model over the test scans, for all its scores
        collected = {}
        for kind in dict.fromkeys(SCORES[m].model for m in scored):
            model = {"closed": m_c, "open": m_o}.get(kind) or load_checkpoint(paths[kind])[0]
            methods = [m for m in scored if SCORES[m].model == kind]
            collected |= collect_methods(model, test, split, methods, device)
    scores = {m: _subsample(collected[m]) for m in scored}
    written = [save_png(score_histograms({"msp": scores["msp"], "real": scores["real"]}),
                        figs / f"fig3_scores_{world}.png"),
               save_png(pr_roc_curves(scores), figs / f"pr_roc_{world}.png")]
    sweep_keys = sorted({k.split("=")[0] for k in result["variants"] if "=" in k})
    if sweep_keys:
        points = {p: [(float(k.split("=")[1]), seed_rows(result, k))
                      for k in result["variants"] if k.startswith(p + "=")]
                  for p in sweep_keys}
        # the recipe's value of each parameter: the sweep point that is the "real" run itself
        recipe = {p: v for p, pts in points.items() for v, rows in pts
                  if rows[0] == result["variants"]["real"]}
        written.append(save_png(sweep_plot(points, recipe), figs / f"fig6_sweeps_{world}.png"))
    scan = test[typical_scan_of(collected["msp"], collected["real"])]
    written.append(render_comparison(m_c, m_o, scan, split,
                                     figs / f"fig5_open_vs_closed_{world}.png", device))
    written.append(render_score_ranks(m_c, m_o, scan, split,
                                      figs / f"fig5_score_ranks_{world}.png", device))
    return written
