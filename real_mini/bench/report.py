"""Benchmarks against the speed and memory budgets of the project (``real-mini bench``).

Every measurement is repeated; we report the median and the spread (min, max
and the interquartile range) next to its budget and next to a reference
measured in the same run on the same machine, so a number is never read
without its context. Results go to ``<out>/bench.json`` and
``<out>/bench.md`` (written atomically) and the scaling plot to
``renders/bench_scaling.png``.

Nothing here is asserted by the unit tests: wall-clock times depend on the
machine and on its background load, which the report records.

Measured:

* unknown-object synthesis per 120k-point KITTI-world scan
  (:func:`real_mini.training.synthesis.synthesize_unknowns`) against a plain
  per-instance Python loop (:func:`naive_synthesis`);
* world + scan generation (scans/s) with the share of Open3D ray casting;
* inference latency per full scan and training throughput of ``RealNet``
  (default :class:`ModelConfig`, KITTI geometry), parameter count, peak RSS;
* off-screen rendering of 120k points at 1280x720, Open3D vs. the fallback
  rasteriser, first frame and steady state;
* scaling: inference time / memory vs. points per scan and training time vs.
  number of scans.
"""


from __future__ import annotations

import os
import time
from pathlib import Path

from real_mini.bench.cases import (
    bench_generation,
    bench_generation_pool,
    bench_model,
    bench_render,
    bench_scaling,
    bench_synthesis,
    plot_scaling,
)
from real_mini.bench.learning import DESCRIPTIONS, bench_learning, plot_learning
from real_mini.bench.measure import BUDGETS, CASES, CPU_FLAGS, machine
from real_mini.data.formats import write_bytes_atomic, write_json_atomic


def _fmt(s: dict, unit: str = "", digits: int = 1) -> str:
    return (f"{s['median']:.{digits}f}{unit} (min {s['min']:.{digits}f}, max "
            f"{s['max']:.{digits}f}, IQR {s['iqr']:.{digits}f}; n={s['n']})")


def markdown(r: dict) -> str:
    m = r["machine"]
    rows = ["| item | measured: median (spread) | budget | reference (same run) | within |",
            "|---|---|---|---|---|"]
    if "synthesis" in r:
        s = r["synthesis"]
        rows.append(f"| unknown-object synthesis, {s['points']:,}-point scan, "
                    f"{s['syn_instances']} instances, p_syn=1 | "
                    f"{_fmt(s['vectorised_ms'], ' ms', 3)}"
                    f" | <= 1 ms | naive per-instance loop {_fmt(s['naive_loop_ms'], ' ms', 2)} | "
                    f"{'yes' if s['vectorised_ms']['median'] <= 1 else 'NO'} |")
    for g in r.get("generation", []):
        rows.append(f"| world + scan generation ({g['world']}, {g['mean_points']:,.0f} pts), "
                    f"1 process | {g['scans_per_s']:.1f} scans/s; "
                    f"{_fmt(g['ms_per_scan'], ' ms/scan', 0)} | >= 20 scans/s | ray casting "
                    f"{100 * g['ray_cast_share']:.0f} % ({g['ray_cast_ms']['median']:.0f} ms) | "
                    f"{'yes' if g['scans_per_s'] >= 20 else 'NO'} |")
    if "generation_pool" in r:
        g = r["generation_pool"]
        rows.append(f"| world + scan generation ({g['world']}), {g['workers']} processes | "
                    f"{g['scans_per_s']:.1f} scans/s | >= 20 scans/s | 1-process row above | "
                    f"{'yes' if g['scans_per_s'] >= 20 else 'NO'} |")
    model = r.get("model", {})
    for name, b in model.items():
        others = [(k, o) for k, o in model.items()
                  if o["backbone"] == b["backbone"] and o["threads"] != b["threads"]]
        ref_inf = "; ".join(f"{o['threads']} thread(s): {o['inference_ms']['median']:.0f} ms"
                            for _, o in others) or "-"
        ref_tr = "; ".join(f"{o['threads']} thread(s): {o['train_scans_per_s']:.2f} scans/s"
                           for _, o in others) or "-"
        rows.append(f"| inference, {name} ({b['parameters']:,} params), one {b['points']:,}-pt "
                    f"scan | {_fmt(b['inference_ms'], ' ms', 0)} | <= 100 ms | {ref_inf} | "
                    f"{'yes' if b['inference_ms']['median'] <= 100 else 'NO'} |")
        if "inference_folded_ms" in b:
            f = b["inference_folded_ms"]
            rows.append(f"| inference, {name}, BatchNorm folded (`fold_batchnorm`) | "
                        f"{_fmt(f, ' ms', 0)} | <= 100 ms | unfolded: "
                        f"{b['inference_ms']['median']:.0f} ms | "
                        f"{'yes' if f['median'] <= 100 else 'NO'} |")
        if "inference_active_ms" in b:
            a, policy = b["inference_active_ms"], b.get("omp_wait_policy", "PASSIVE")
            label = (f"| inference, {name}, `OMP_WAIT_POLICY=ACTIVE` (a machine that runs "
                     f"only the model) | ")
            if "error" in a:
                rows.append(label + f"not measured: {a['error']} | <= 100 ms | - | - |")
            else:
                note = " (the default, for shared machines)" if policy == "PASSIVE" else ""
                rows.append(label + f"{_fmt(a, ' ms', 0)} | <= 100 ms | {policy}{note}: "
                            f"{b['inference_ms']['median']:.0f} ms | "
                            f"{'yes' if a['median'] <= 100 else 'NO'} |")
        rows.append(f"| training, {name}, batch of 2 scans (fwd + bwd + Adam) | "
                    f"{b['train_scans_per_s']:.2f} scans/s; "
                    f"{_fmt(b['train_s_per_batch'], ' s/batch', 2)} | (none) | {ref_tr} | - |")
        peak = max(b["inference_peak_rss_gb"], b["train_peak_rss_gb"])
        rows.append(f"| peak memory (RSS), {name} | inference {b['inference_peak_rss_gb']:.2f} GB, "
                    f"training {b['train_peak_rss_gb']:.2f} GB | <= 3 GB | RSS with the model "
                    f"loaded {b['rss_before_gb']:.2f} GB | {'yes' if peak <= 3 else 'NO'} |")
    if "render" in r:
        rd = r["render"]
        fb = rd["fallback"]
        for name in ("open3d", "fallback"):
            x = rd[name]
            if not x.get("available"):
                rows.append(f"| render {rd['points']:,} pts {rd['size']}, {name} | unavailable "
                            f"({x['reason']}) | <= 1 s | - | - |")
                continue
            ref = (f"fallback steady {fb['steady_s']['median']:.2f} s" if name == "open3d"
                   else "Open3D row above")
            rows.append(f"| render {rd['points']:,} pts {rd['size']}, {name} | first frame "
                        f"{x['first_frame_s']:.2f} s; steady {_fmt(x['steady_s'], ' s', 2)} | "
                        f"<= 1 s | {ref} | "
                        f"{'yes' if x['steady_s']['median'] <= 1 else 'NO'} |")
            if "render_process_rss_mb" in x:
                grown, limit = x["render_process_growth_mb"], x["recycle_limit_mb"]
                rows.append(f"| render process memory after the frames above | "
                            f"{x['render_process_rss_mb']:.0f} MB (grown {grown:.0f} MB, "
                            f"{x['render_processes_started']} started) | recycled past "
                            f"{limit:.0f} MB | - | {'yes' if grown <= limit + 100 else 'NO'} |")
    if "scaling" in r:
        for x in r["scaling"]["inference"]:
            rows.append(f"| scaling: inference at {x['points']:,} pts | "
                        f"{_fmt(x['ms'], ' ms', 0)}; peak RSS {x['peak_rss_gb']:.2f} GB "
                        f"(before {x['rss_before_gb']:.2f}) | <= 100 ms, 3 GB | 120k row | "
                        f"{'yes' if x['ms']['median'] <= 100 else 'NO'} |")
        for x in r["scaling"]["training"]:
            rows.append(f"| scaling: one training epoch of {x['scans']} scans (batch 2) | "
                        f"{x['epoch_s']['median']:.2f} s (n={x['epoch_s']['n']}); peak RSS "
                        f"{x['peak_rss_gb']:.2f} GB | (none) | smallest row | - |")
    tables = []
    if len(rows) > 2:  # something of the main table was measured
        rows.append("| `reproduce --quick`, by stage | see benchmarks/README.md | <= 10 min | - "
                    "| - |")
        rows.append("| notebook suite under nbval | see benchmarks/README.md | <= 10 min | - | - |")
        tables.append("\n".join(rows))
    if "learning" in r:
        tables.append(learning_markdown(r["learning"]))
    where = m["platform"]
    if "cpu" in m:  # recorded since session 35
        flags = ", ".join(m["cpu"]["flags"]) or "none of " + ", ".join(CPU_FLAGS)
        where = f"{m['cpu']['model']}; {flags}; {where}"
    head = (f"Measured {r['started']} on {m['cpus']} CPUs ({where}), torch "
            f"{m['torch']} with {m['torch_threads']} threads, OMP_WAIT_POLICY "
            f"{m['OMP_WAIT_POLICY']}; load average (1 min) "
            f"{m['load_average_1min']} at the start and {r['load_average_end']} at the end"
            f"{' (--quick)' if r['quick'] else ''}; total {r['seconds']:.0f} s.\n\n")
    return head + "\n\n".join(tables) + "\n"


def learning_markdown(learning: dict) -> str:
    """The learning curve as a table: test mIoU_old of M_c after each training budget."""
    budgets = learning["budgets_s"]
    head = ("| M_c recipe | " + " | ".join(f"{b / 60:g} min" for b in budgets) + " |\n"
            + "|---" * (len(budgets) + 1) + "|\n")
    rows = []
    for name, rec in learning["recipes"].items():
        cells = [f"{p['miou_old']:.1f} ({p['epochs']} ep, {p['train_s']:.0f} s)"
                 for p in rec["points"]]
        what = DESCRIPTIONS.get(name) or ", ".join(f"{k}={v}" for k, v in rec["overrides"].items())
        rows.append(f"| {name} ({what}) | " + " | ".join(cells) + " |")
    return (f"Learning curve: test mIoU_old (%) of M_c on the quick {learning['world']} world "
            f"({learning['sizes']['train']} train scans), each budget a whole schedule "
            "(epochs, training seconds):\n\n" + head + "\n".join(rows) + "\n")


def run_benchmarks(out: str | os.PathLike = "benchmarks/results", quick: bool = False,
                   plot: str | os.PathLike | None = "renders/bench_scaling.png",
                   only: tuple[str, ...] | None = None) -> dict:
    """Run the benchmarks; write ``bench.json`` / ``bench.md`` under ``out``; return the results."""
    t0 = time.perf_counter()
    repeats = 3 if quick else 7
    want = set(only or CASES)
    r: dict = {"started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
               "quick": quick, "machine": machine(), "budgets": BUDGETS}
    if "synthesis" in want:
        r["synthesis"] = bench_synthesis(repeats)
    if "generation" in want:
        r["generation"] = [bench_generation(w, 8 if quick else 40) for w in ("kitti", "nuscenes")]
        r["generation_pool"] = bench_generation_pool("kitti", 8 if quick else 40)
    if "model" in want:
        r["model"] = bench_model(repeats)
    if "render" in want:
        r["render"] = bench_render(repeats)
    if "scaling" in want:
        r["scaling"] = bench_scaling(2 if quick else 5, (2, 4) if quick else (2, 4, 8))
        if plot:
            r["plot"] = str(plot_scaling(r["scaling"], plot))
    if "learning" in want:
        r["learning"] = bench_learning(quick)
        if plot:
            r["learning_plot"] = str(plot_learning(r["learning"],
                                                   Path(plot).with_name("bench_learning.png")))
    r["seconds"] = time.perf_counter() - t0
    r["load_average_end"] = round(os.getloadavg()[0], 2)
    r["markdown"] = markdown(r)
    out = Path(out)
    write_json_atomic(out / "bench.json", r)
    write_bytes_atomic(out / "bench.md", r["markdown"].encode())
    return r
