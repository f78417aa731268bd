"""The measurements of ``real-mini bench``: synthesis, generation, model, rendering, scaling."""

from __future__ import annotations

import gc
import os
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from real_mini.bench.measure import (
    BUDGETS,
    SCALING_POINTS,
    kitti_scan,
    peak_rss_gb,
    peak_rss_since_reset_gb,
    repeat,
    reset_peak_rss,
    resize_scan,
    rss_gb,
    summarize,
)


# ------------------------------------------------------------------ synthesis
def naive_synthesis(points, labels, instance, syn_classes, rng, p_syn=0.5, min_points=20):
    """The reference: a plain Python loop over instances, boolean mask per instance."""
    from real_mini.data.taxonomy import UNKNOWN
    from real_mini.training.synthesis import GROW, SHRINK

    out, new_labels = points.copy(), labels.copy()
    mask = np.zeros(len(labels), bool)
    for inst_id in np.unique(instance[instance > 0]):
        sel = instance == inst_id
        if labels[sel][0] not in syn_classes or sel.sum() < min_points:
            continue
        if rng.random() >= p_syn:
            continue
        lo, hi = GROW if rng.random() < 0.5 else SHRINK
        s = rng.uniform(lo, hi)
        xyz = out[sel, :3]
        c = xyz.mean(axis=0)
        out[sel, :3] = c + s * (xyz - c)
        new_labels[sel] = UNKNOWN
        mask |= sel
    return out, new_labels, mask


def bench_synthesis(repeats: int) -> dict:
    from real_mini.data.dataset import model_labels
    from real_mini.data.taxonomy import get_split
    from real_mini.training.synthesis import synthesize_unknowns

    split = get_split("kitti")
    scan = kitti_scan(0)
    labels = model_labels(scan, split, "closed")
    syn = split.model_ids(split.k_syn)
    n = max(repeats * 20, 50)  # sub-millisecond: many repeats are cheap
    rng = np.random.default_rng(0)
    vec = repeat(lambda: synthesize_unknowns(scan.points, labels, scan.instance, syn, rng,
                                             p_syn=1.0), n, warmup=3)
    ref = repeat(lambda: naive_synthesis(scan.points, labels, scan.instance, syn, rng,
                                         p_syn=1.0), max(repeats * 4, 10), warmup=1)
    n_inst = int(np.unique(scan.instance[np.isin(labels, syn) & (scan.instance > 0)]).size)
    return {"points": len(scan), "syn_instances": n_inst, "p_syn": 1.0,
            "vectorised_ms": _scale(summarize(vec), 1e3),
            "naive_loop_ms": _scale(summarize(ref), 1e3),
            "budget_ms": BUDGETS["synthesis_ms"]}


def _scale(s: dict, k: float) -> dict:
    return {key: (v * k if key in ("median", "min", "max", "iqr") else v) for key, v in s.items()}


# ------------------------------------------------------------------ generation
def bench_generation(world: str, n: int) -> dict:
    """World + scan generation: scans/s and the ray-casting share (BVH build + cast_rays)."""
    from real_mini.data import world as W

    cfg = W.world_config(world)
    W._generate(cfg, 10_000)  # warm template caches and Open3D
    per_scan, cast, pts = [], [], []
    for seed in range(n):
        t0 = time.perf_counter()
        scan, cast_s, _ = W._generate(cfg, seed)
        per_scan.append(time.perf_counter() - t0)
        cast.append(cast_s)
        pts.append(len(scan))
    total = sum(per_scan)
    return {"world": world, "scans": n, "scans_per_s": n / total,
            "ms_per_scan": _scale(summarize(per_scan), 1e3),
            "ray_cast_ms": _scale(summarize(cast), 1e3),
            "ray_cast_share": sum(cast) / total, "mean_points": float(np.mean(pts)),
            "budget_scans_per_s": BUDGETS["generation_scans_per_s"]}


def _one_scan(args: tuple[str, int]) -> int:
    from real_mini.data import world as W

    return len(W.generate_scan(W.world_config(args[0]), args[1]))


def bench_generation_pool(world: str, n: int, workers: int = 2) -> dict:
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers) as ex:
        list(ex.map(_one_scan, [(world, 10_000 + i) for i in range(workers)]))  # warm up
        t0 = time.perf_counter()
        list(ex.map(_one_scan, [(world, s) for s in range(n)], chunksize=max(1, n // 8)))
        dt = time.perf_counter() - t0
    return {"world": world, "workers": workers, "scans": n, "scans_per_s": n / dt}


# ------------------------------------------------------------------ model
def _model(backbone: str, num_redundant: int = 3):
    from real_mini.data.taxonomy import get_split
    from real_mini.data.worlds import get_world
    from real_mini.model.network import ModelConfig, RealNet

    split = get_split("kitti")
    return RealNet(ModelConfig(num_classes=split.num_old, num_redundant=num_redundant,
                               backbone=backbone, **get_world("kitti").geometry))


def _inputs(points_list: list[np.ndarray]):
    import torch

    pts = torch.from_numpy(np.concatenate(points_list).astype(np.float32))
    sizes = torch.tensor([len(p) for p in points_list])
    batch = torch.repeat_interleave(torch.arange(len(points_list)), sizes)
    return pts, batch, len(points_list)


def inference_fn(model, points: np.ndarray):
    import torch

    pts, batch, b = _inputs([points])
    model.eval()

    def run():
        with torch.inference_mode():
            return model.logits_open(model(pts, batch, b))

    return run


def train_step_fn(model, scans: list[np.ndarray], labels: list[np.ndarray], batch_size: int = 2):
    """One pass (forward, backward, Adam step) over ``scans`` in batches of ``batch_size``."""
    import torch

    from real_mini.training.losses import closed_loss

    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    batches = []
    for i in range(0, len(scans), batch_size):
        pts, batch, b = _inputs(scans[i:i + batch_size])
        batches.append((pts, batch, b, torch.from_numpy(np.concatenate(labels[i:i + batch_size]))))

    def run():
        model.train()
        for pts, batch, b, lab in batches:
            loss, _ = closed_loss(model.logits_closed(model(pts, batch, b)), lab)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    return run


def bench_model(repeats: int) -> dict:
    """Inference and training of each backbone, at torch's thread count and at 1 thread.

    The 1-thread row is the reference: on a shared 2-core machine, OpenMP
    threads that spin while waiting can make 2 threads far slower than 1
    (``OMP_WAIT_POLICY=PASSIVE`` avoids it; see benchmarks/README.md).
    """
    import torch

    from real_mini.data.dataset import model_labels
    from real_mini.data.taxonomy import get_split
    from real_mini.model.backbone import BACKBONES

    split = get_split("kitti")
    scans = [kitti_scan(s) for s in range(2)]
    labels = [model_labels(s, split, "closed") for s in scans]
    out = {}
    default_threads = torch.get_num_threads()
    try:
        for name in BACKBONES:
            for threads in sorted({default_threads, 1}, reverse=True):
                torch.set_num_threads(threads)
                out[f"{name}, {threads} thread{'s' if threads > 1 else ''}"] = _bench_one(
                    name, threads, scans, labels, repeats)
    finally:
        torch.set_num_threads(default_threads)
    return out


def inference_samples(backbone: str, threads: int, repeats: int) -> list[float]:
    """Seconds per inference of one KITTI-world scan (scan 0) by a fresh ``backbone`` model."""
    import torch

    torch.set_num_threads(threads)
    return repeat(inference_fn(_model(backbone), kitti_scan(0).points), repeats, warmup=1)


def inference_under_policy(backbone: str, threads: int, repeats: int, policy: str) -> dict:
    """:func:`inference_samples` in a child process with ``OMP_WAIT_POLICY=policy``.

    OpenMP reads the policy once, when torch loads, so another policy needs another
    process. ``ACTIVE`` (threads spin between parallel regions) suits a machine that runs
    only the model; real-mini's ``PASSIVE`` default suits a shared one (``real_mini/__init__``).
    """
    import json
    import sys

    code = ("import json, sys; from real_mini.bench.cases import inference_samples; "
            "print(json.dumps(inference_samples(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))))")
    env = {**os.environ, "OMP_WAIT_POLICY": policy}
    out = subprocess.run([sys.executable, "-c", code, backbone, str(threads), str(repeats)],
                         env=env, capture_output=True, text=True, timeout=600)
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        tail = " | ".join(out.stderr.strip().splitlines()[-3:]) or "no output"
        raise RuntimeError(f"inference with OMP_WAIT_POLICY={policy} in a child process "
                           f"failed (exit {out.returncode}): {tail}")
    return _scale(summarize(json.loads(lines[-1])), 1e3)


def _bench_one(name: str, threads: int, scans, labels, repeats: int) -> dict:
    from real_mini.model.fusion import fold_batchnorm

    model = _model(name)
    gc.collect()
    rss0 = rss_gb()
    reset_peak_rss()
    inf = repeat(inference_fn(model, scans[0].points), repeats, warmup=1)
    inf_peak = peak_rss_since_reset_gb()
    # the same model with its BatchNorms folded into the layers before them (model/fusion.py)
    folded = repeat(inference_fn(fold_batchnorm(model), scans[0].points), repeats, warmup=1)
    # at 2+ threads the wait policy matters: the same inference with spinning threads
    active = None
    if threads > 1 and os.environ.get("OMP_WAIT_POLICY", "").upper() != "ACTIVE":
        try:
            active = inference_under_policy(name, threads, repeats, "ACTIVE")
        except (RuntimeError, subprocess.TimeoutExpired) as e:  # the other rows still count
            active = {"error": str(e)}
    closed = _model(name, num_redundant=0)
    step = train_step_fn(closed, [s.points for s in scans], labels, batch_size=2)
    reset_peak_rss()
    tr = repeat(step, max(2, repeats // 2), warmup=1)
    train_peak = peak_rss_since_reset_gb()
    return {
        "backbone": name, "threads": threads,
        "parameters": model.num_parameters(), "points": len(scans[0]),
        "inference_ms": _scale(summarize(inf), 1e3),
        "inference_folded_ms": _scale(summarize(folded), 1e3),
        **({"inference_active_ms": active} if active else {}),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
        "train_batch": 2, "train_s_per_batch": summarize(tr),
        "train_scans_per_s": 2 / statistics.median(tr),
        "rss_before_gb": rss0, "peak_rss_gb": peak_rss_gb(),
        "inference_peak_rss_gb": inf_peak, "train_peak_rss_gb": train_peak,
        "budget_inference_ms": BUDGETS["inference_ms"],
        "budget_peak_memory_gb": BUDGETS["peak_memory_gb"],
    }


# ------------------------------------------------------------------ rendering
def bench_render(repeats: int) -> dict:
    from real_mini.data.taxonomy import SEMANTIC_KITTI
    from real_mini.rendering import Camera, render_points, scan_colors
    from real_mini.rendering.renderer import backend
    from real_mini.rendering.server import RECYCLE_MB, server

    scan = kitti_scan(0)
    pts = resize_scan(scan.points, 120_000, np.random.default_rng(0))
    rgb, _ = scan_colors(type(scan)(pts, name="bench"), SEMANTIC_KITTI, "height")
    cam = Camera.chase()
    out = {"points": len(pts), "size": "1280x720", "budget_s": BUDGETS["render_s"]}
    usable = backend()  # probes Open3D in a subprocess first: a broken driver cannot crash us
    for name in ("open3d", "fallback"):
        if name == "open3d" and usable != "open3d":
            out[name] = {"available": False, "reason": f"backend() chose {usable}"}
            continue
        fn = lambda n=name: render_points(pts[:, :3], rgb, cam, 1280, 720, 2.0,  # noqa: E731
                                          backend_name=n)
        t0 = time.perf_counter()
        fn()
        first = time.perf_counter() - t0
        out[name] = {"available": True, "first_frame_s": first,
                     "steady_s": summarize(repeat(fn, repeats, warmup=0))}
        if name == "open3d":  # the child process that renders (rendering/server.py)
            srv = server()
            out[name].update(render_process_rss_mb=srv.rss_mb,
                             render_process_growth_mb=srv.rss_mb - srv.base_rss_mb,
                             render_processes_started=srv.started,
                             recycle_limit_mb=RECYCLE_MB)
    return out


# ------------------------------------------------------------------ scaling
def bench_scaling(repeats: int, train_scans: tuple[int, ...]) -> dict:
    from real_mini.data.dataset import model_labels
    from real_mini.data.taxonomy import get_split

    split = get_split("kitti")
    scan = kitti_scan(0)
    rng = np.random.default_rng(0)
    model = _model()
    inference = []
    for n in SCALING_POINTS:  # peak RSS is reset before each size (Linux clear_refs)
        pts = resize_scan(scan.points, n, rng)
        gc.collect()
        rss0 = rss_gb()
        reset_peak_rss()
        t = repeat(inference_fn(model, pts), repeats, warmup=1)
        inference.append({"points": n, "ms": _scale(summarize(t), 1e3), "rss_before_gb": rss0,
                          "peak_rss_gb": peak_rss_since_reset_gb()})
    pool = [kitti_scan(s) for s in range(max(train_scans))]
    labels = [model_labels(s, split, "closed") for s in pool]
    training = []
    for k in train_scans:
        closed = _model(num_redundant=0)
        step = train_step_fn(closed, [s.points for s in pool[:k]], labels[:k], batch_size=2)
        reset_peak_rss()
        t = repeat(step, 1, warmup=1)
        training.append({"scans": k, "epoch_s": summarize(t),
                         "peak_rss_gb": peak_rss_since_reset_gb()})
    return {"inference": inference, "training": training}


def plot_scaling(scaling: dict, path: str | os.PathLike) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from real_mini.rendering.figures import save_png

    fig = Figure(figsize=(12, 3.8), dpi=100)
    a, b, c = fig.subplots(1, 3)
    inf = scaling["inference"]
    n = [r["points"] / 1000 for r in inf]
    a.errorbar(n, [r["ms"]["median"] for r in inf],
               yerr=[[r["ms"]["median"] - r["ms"]["min"] for r in inf],
                     [r["ms"]["max"] - r["ms"]["median"] for r in inf]], marker="o", capsize=3)
    a.axhline(BUDGETS["inference_ms"], color="r", ls="--", label="budget 100 ms")
    a.set(xlabel="points per scan (k)", ylabel="inference ms (median, min-max)",
          title="inference vs points")
    a.legend()
    b.plot(n, [r["rss_before_gb"] for r in inf], marker="o", label="RSS before (model loaded)")
    b.plot(n, [r["peak_rss_gb"] for r in inf], marker="s", label="peak RSS during inference")
    b.axhline(BUDGETS["peak_memory_gb"], color="r", ls="--", label="budget 3 GB")
    b.set(xlabel="points per scan (k)", ylabel="GB", title="memory vs points")
    b.legend()
    tr = scaling["training"]
    c.plot([r["scans"] for r in tr], [r["epoch_s"]["median"] for r in tr], marker="o")
    c.set(xlabel="scans per epoch", ylabel="seconds per epoch", title="training vs scans")
    for ax in (a, b, c):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_png(fig, path)
