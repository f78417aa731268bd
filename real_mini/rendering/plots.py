"""Matplotlib plots of the OSeg experiments: score histograms (Fig. 3), PR / ROC
curves (Tab. 1 methods) and hyper-parameter sweeps (Fig. 6). Agg canvas only."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from real_mini.evaluation.metrics import binary_curve
from real_mini.evaluation.scores import SCORES


def _display(method: str) -> str:
    return SCORES[method].display if method in SCORES else method


def _figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def score_histograms(
    scores: Mapping[str, tuple[np.ndarray, np.ndarray]], bins: int = 40
) -> Figure:
    """Fig. 3: per method, the unknown score of old-class vs novel points.

    Top row: densities (each group's shape); bottom row: point counts on a log axis,
    which shows what the densities hide: novel points are about 1 in 100, so even a
    thin tail of old points outnumbers them at high scores (why AUPR stays low).
    """
    fig = _figure(4.2 * len(scores), 5.6)
    axes = fig.subplots(2, len(scores), squeeze=False)
    for k, (method, (is_unknown, s)) in enumerate(scores.items()):
        lo, hi = float(np.min(s)), float(np.max(s))
        edges = np.linspace(lo, hi if hi > lo else lo + 1, bins + 1)
        n_old, n_new = int((~is_unknown).sum()), int(is_unknown.sum())
        for ax, density in ((axes[0, k], True), (axes[1, k], False)):
            ax.hist(s[~is_unknown], edges, density=density, alpha=0.6, color="tab:blue",
                    label=f"old classes ({n_old:,} points)")
            ax.hist(s[is_unknown], edges, density=density, alpha=0.6, color="deeppink",
                    label=f"novel = unknown ({n_new:,})")
            ax.set_xlabel("unknown score (higher: more likely unknown)")
        axes[0, k].set_title(f"({chr(97 + k)}) {_display(method)}")
        axes[0, k].set_ylabel("density (each group sums to 1)")
        axes[0, k].legend(fontsize=7)
        axes[1, k].set_yscale("log")
        axes[1, k].set_ylabel("points (log scale)")
    fig.tight_layout()
    return fig


def pr_roc_curves(scores: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> Figure:
    """PR and ROC curves of each method (unknown = positive)."""
    fig = _figure(9.0, 4.0)
    ax_pr, ax_roc = fig.subplots(1, 2)
    for method, (is_unknown, s) in scores.items():
        tp, fp, _ = binary_curve(is_unknown, s)
        n_pos, n_neg = max(int(is_unknown.sum()), 1), max(int((~is_unknown).sum()), 1)
        name = _display(method)
        ax_pr.plot(np.r_[0, tp / n_pos], np.r_[1, tp / (tp + fp)], label=name)
        ax_roc.plot(np.r_[0, fp / n_neg], np.r_[0, tp / n_pos], label=name)
    # a random score has precision = the share of novel points at every recall (every method
    # is scored on the same points)
    prevalence = float(np.mean(next(iter(scores.values()))[0]))
    ax_pr.axhline(prevalence, color="0.5", lw=0.8, ls="--",
                  label=f"random score ({100 * prevalence:.1f} % novel)")
    # novel points are about 1 % of a scan, so every score but the upper bound's keeps its
    # precision near the floor: a log axis keeps the methods apart
    ax_pr.set_yscale("log")
    ax_pr.set(xlabel="recall", ylabel="precision (log scale)", title="precision-recall",
              xlim=(0, 1), ylim=(min(prevalence / 3, 0.1), 1.05))
    ax_roc.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax_roc.set(xlabel="false positive rate", ylabel="true positive rate", title="ROC",
               xlim=(0, 1), ylim=(0, 1.02))
    # one legend for both panels, below them: inside, it hid the top of the curves
    fig.legend(*ax_pr.get_legend_handles_labels(), loc="lower center", ncol=6, fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def sweep_plot(sweeps: Mapping[str, Sequence[tuple[float, Sequence[dict]]]],
               recipe: Mapping[str, float] | None = None) -> Figure:
    """The paper's Fig. 6: AUPR, AUROC and mIoU_old against each swept hyper-parameter.

    ``sweeps`` maps a parameter to its points, each (value, one result row per training
    seed). One row per metric with its own zoomed axis (the differences are a few points),
    test solid and val dashed (val is where a value would be chosen); a point with several
    seeds is their mean with a bar from the lowest to the highest. ``recipe`` (parameter ->
    value) marks the value every other sweep holds fixed; where the recipe's point has
    several seeds, their range is shaded across its panel: the seed noise that a difference
    between sweep points must exceed to mean anything.
    """
    recipe = recipe or {}
    metrics = (("aupr", "AUPR"), ("auroc", "AUROC"), ("miou_old", "mIoU_old"))
    counts = [len(rows) for points in sweeps.values() for _, rows in points]
    recipe_seeds = max((len(rows) for p, points in sweeps.items() for v, rows in points
                        if v == recipe.get(p)), default=1)
    fig = _figure(3.6 * len(sweeps), 6.4)
    axes = fig.subplots(len(metrics), len(sweeps), squeeze=False)
    for col, (param, points) in enumerate(sweeps.items()):
        points = sorted(points, key=lambda p: p[0])
        x = np.arange(len(points))
        swept = [p[0] for p in points]
        for row, (key, name) in enumerate(metrics):
            ax = axes[row, col]
            for split, style, colour, shift in (("test", "o-", "tab:blue", -0.04),
                                                ("val", "s--", "tab:orange", 0.04)):
                if split == "val" and not all("val" in r for _, rows in points for r in rows):
                    continue
                values = [[(r if split == "test" else r["val"])[key] for r in rows]
                          for _, rows in points]
                mean = np.array([np.mean(v) for v in values])
                ax.plot(x + shift, mean, style, color=colour, label=split)
                multi = [i for i, v in enumerate(values) if len(v) > 1]
                if multi:
                    low = [mean[i] - min(values[i]) for i in multi]
                    high = [max(values[i]) - mean[i] for i in multi]
                    ax.errorbar(x[multi] + shift, mean[multi], yerr=[low, high], fmt="none",
                                ecolor=colour, capsize=3, alpha=0.7)
                if recipe.get(param) in swept and recipe_seeds > 1:
                    at = values[swept.index(recipe[param])]
                    ax.axhspan(min(at), max(at), color=colour, alpha=0.12, lw=0, zorder=0,
                               label=f"{split}: the recipe's seed range")
            ax.set_xticks(list(x), [f"{v:g}" + ("\n(recipe)" if v == recipe.get(param) else "")
                                    for v in swept])
            if recipe.get(param) in swept:
                ax.axvline(swept.index(recipe[param]), color="0.6", lw=1, ls=":", zorder=0)
            ax.margins(y=0.25)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(f"{name} (%)")
            if row == len(metrics) - 1:
                ax.set_xlabel(param)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    if min(counts) > 1:
        seeds = f"mean and range over {min(counts)} training seeds of M_o (one M_c)"
    elif recipe_seeds > 1:
        seeds = (f"one seed per point, the recipe the mean of {recipe_seeds}; shaded: the "
                 f"recipe's range over {recipe_seeds} training seeds of M_o (one M_c)")
    else:
        seeds = "one seed per point"
    fig.suptitle(f"sweeps around the protocol's recipe: one parameter changed at a time\n"
                 f"{seeds}", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def learning_curve_plot(points: Sequence[Mapping]) -> Figure:
    """Val mIoU_old against the number of real train scans, one line per init (from scratch,
    from a synthetic world's M_c); every point trained with the same number of steps."""
    fig = _figure(5.2, 3.4)
    ax = fig.subplots()
    styles = {"scratch": ("o-", "tab:blue", "from scratch"),
              "world": ("s-", "tab:orange", "from the KITTI world's M_c")}
    for init in sorted({p["init"] for p in points}, reverse=True):
        pts = sorted((p for p in points if p["init"] == init), key=lambda p: p["scans"])
        marker, color, label = styles.get(init, ("^-", "tab:green", init))
        ax.plot([p["scans"] for p in pts], [p["miou_old"] for p in pts], marker, color=color,
                label=label)
    scans = sorted({p["scans"] for p in points})
    ax.set_xscale("log", base=2)
    ax.set_xticks(scans, [str(n) for n in scans])
    ax.minorticks_off()
    ax.set_xlabel("real train scans")
    ax.set_ylabel("val mIoU_old (%)")
    steps = sorted({p["steps"] for p in points})
    ax.set_title(f"real SemanticKITTI val: {'/'.join(map(str, steps))} optimizer steps and "
                 "one seed per point", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def discoveries_birdseye(ax, xyz: np.ndarray, flagged: np.ndarray, objects: Sequence,
                         labelled: Sequence[bool]) -> None:
    """The open-world loop's discovery from above on ``ax``: the scan in grey, flagged
    points pink, each discovered object's box (green: the annotator labels it, orange:
    not) with its number. ``objects`` are :class:`~real_mini.evaluation.discovery.UnknownObject`."""
    from matplotlib.patches import Rectangle

    ax.scatter(xyz[:, 0], xyz[:, 1], s=0.2, c="0.75", rasterized=True)
    ax.scatter(xyz[flagged, 0], xyz[flagged, 1], s=1.0, c="#ff3d63")
    for k, (o, ok) in enumerate(zip(objects, labelled, strict=True)):
        ax.add_patch(Rectangle(tuple(o.box_min[:2]), *o.size[:2], fill=False, lw=1.5,
                               ec="green" if ok else "darkorange"))
        ax.annotate(str(k), tuple(o.box_max[:2]), fontsize=9)
    lo = np.min([o.box_min[:2] for o in objects] + [np.full(2, -15.0)], axis=0) - 3.0
    hi = np.max([o.box_max[:2] for o in objects] + [np.full(2, 15.0)], axis=0) + 3.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)
