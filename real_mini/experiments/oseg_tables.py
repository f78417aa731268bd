"""The OSeg results of :func:`~real_mini.experiments.oseg.run_oseg` as Markdown: Tab. 1 with
REAL's seed spread and the per-class table, Tab. 2 and the synthesis ablation, Fig. 6's
sweep table. Pure functions of the result dict, so committed JSON renders to the committed
tables (``scripts/publish_results.py``, ``tests/test_readme.py``)."""

from __future__ import annotations

import numpy as np

from real_mini.evaluation.evaluate import per_class_markdown, scans_named, table1_markdown
from real_mini.evaluation.intervals import intervals_markdown

_METRIC_HEAD = "AUPR | AUROC | mIoU_old | val AUPR | val AUROC | val mIoU_old |"
_METRIC_RULE = "---|---|---|---|---|---|"


def _metric_cells(r: dict, has_score: bool = True) -> str:
    """Test AUPR / AUROC / mIoU_old, then val's (– for a run evaluated before val rows, and
    for the AUPR / AUROC of a model without an unknown score)."""
    keys = ("aupr", "auroc", "miou_old") if has_score else (None, None, "miou_old")
    v = r.get("val", {})
    cells = [r.get(k) for k in keys] + [v.get(k) for k in keys]
    return " | ".join("–" if c is None else f"{c:.1f}" for c in cells) + " |"


def seed_rows(result: dict, variant: str) -> list[dict]:
    """A variant's rows: the protocol's seed, then its further seeds (none in results
    written without ``Protocol.recipe_seeds``)."""
    return [result["variants"][variant], *result.get("variant_seeds", {}).get(variant, {}).values()]


def _spread(values: list[float]) -> str:
    return f"{np.mean(values):.1f} ({min(values):.1f}-{max(values):.1f})"


def seed_spread_markdown(result: dict) -> str:
    """REAL's row of Tab. 1 over the recipe's seeds: mean (lowest-highest) per metric."""
    rows = seed_rows(result, "real")
    seeds = [str(result.get("seed", 0)), *result["variant_seeds"]["real"]]
    cells = ", ".join(f"{label} {_spread([r[k] for r in rows])}" for k, label in (
        ("aupr", "AUPR"), ("auroc", "AUROC"), ("fpr95", "FPR95"), ("miou_old", "mIoU_old")))
    return (f"REAL over training seeds {', '.join(seeds)} (M_o trained again from the same M_c; "
            f"the row above is seed {seeds[0]}), mean (lowest-highest): {cells}.")


def ablation_markdown(result: dict, scene: str | None = None) -> str:
    """Tab. 2 (M_c, L_cal alone, L_cal + L_syn from the same M_c on the same scans) and
    plain vs ground-aware synthesis, test and val, from a :func:`run_oseg` result."""
    rows, variants = result["table1"], result["variants"]
    _, scene = scans_named(result, scene=scene)
    lines = [f"### Tab. 2: ablation of L_cal and L_syn, {scene}", "",
             "| Row | L_cal | L_syn | " + _METRIC_HEAD, "|---|---|---|" + _METRIC_RULE]
    for i, (name, a, b) in enumerate((("closed", "✗", "✗"), ("lcal_only", "✓", "✗"),
                                      ("real", "✓", "✓")), 1):
        r = rows["closed"] if name == "closed" else variants[name]
        lines.append(f"| {i} | {a} | {b} | {_metric_cells(r, has_score=name != 'closed')}")
    lines += ["", f"### Synthesis: plain rescale (paper) vs ground-aware, {scene}", "",
              "| Synthesis | " + _METRIC_HEAD, "|---|" + _METRIC_RULE]
    for name, label in (("plain", "plain (paper)"), ("ground", "ground-aware")):
        # results written before the "plain" variant existed: plain was the recipe
        lines.append(f"| {label} | {_metric_cells(variants.get(name, variants['real']))}")
    return "\n".join(lines) + "\n"


def oseg_markdown(result: dict, split_name: str | None = None, scene: str | None = None) -> str:
    """Every OSeg table of a :func:`~real_mini.experiments.oseg.run_oseg` result, naming the
    scans scored by :func:`~real_mini.evaluation.evaluate.scans_named`."""
    world, rows, variants = result["world"], result["table1"], result["variants"]
    split_name, scene = scans_named(result, split_name, scene)
    lines = [f"### Tab. 1: open-set semantic segmentation, {scene} ({split_name} split)", "",
             table1_markdown({world: rows}, split_name).rstrip(), "",
             "AUPR = trapezoid area under the PR curve (the authors' evaluation); AUPR (AP) = "
             "average precision. FPR95 = false-positive rate at 95 % TPR. The closed-set row "
             "has no unknown score, so no AUPR, AUROC or FPR95 (the paper prints 0 there).", ""]
    if result.get("table1_intervals"):
        lines += intervals_markdown(result, split_name)
    if result.get("variant_seeds", {}).get("real"):
        lines += [seed_spread_markdown(result), ""]
    if "per_class" in result:
        lines += per_class_markdown(result, split_name, scene)
    if "lcal_only" in variants:
        lines += ablation_markdown(result, scene).splitlines() + [""]
    sweep_keys = sorted({k.split("=")[0] for k in variants if "=" in k})
    if sweep_keys:
        seeds = result.get("variant_seeds", {})
        spread = (f" {split_name} AUPR, {len(seeds.get('real', {})) + 1} seeds | {split_name} "
                  "AUROC, seeds |")
        lines += [f"### Fig. 6: sweeps, {scene}", "",
                  "| Parameter | Value | " + _METRIC_HEAD + (spread if seeds else ""),
                  "|---|---|" + _METRIC_RULE + ("---|---|" if seeds else "")]
        for p in sweep_keys:
            for k in sorted((k for k in variants if k.startswith(p + "=")),
                            key=lambda k: float(k.split("=")[1])):
                cells = _metric_cells(variants[k])
                if seeds:
                    rows_k = seed_rows(result, k)
                    cells += "".join(f" {_spread([r[m] for r in rows_k])} |" if len(rows_k) > 1
                                     else " one seed |" for m in ("aupr", "auroc"))
                lines.append(f"| {p} | {k.split('=')[1]} | {cells}")
        if seeds:
            lines += ["", "The seed columns: mean (lowest-highest) over the protocol's seed and "
                      "its further seeds, every run from the same M_c (the recipe's value of each "
                      "parameter is the recipe's own run, so its range is the seed noise a "
                      "difference between sweep points must exceed); the other columns are the "
                      "protocol's seed."]
        lines.append("")
    t = result["timings_s"]  # in the order the stages ran (the JSON sorts its keys)
    order = ["data", "train closed", "train upper", "train open", "evaluate", "figures"]
    keys = [k for k in order if k in t] + [k for k in t if k not in order]
    lines.append("Time (s): " + ", ".join(f"{k} {t[k]}" for k in keys))
    return "\n".join(lines) + "\n"
