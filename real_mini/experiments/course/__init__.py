"""Helpers of the course notebooks (``notebooks/0*.ipynb``): small, seeded, CPU-sized.

Notebooks call these so that no cell carries more than a few lines of logic.
Every figure uses one image size (:data:`RENDER_SIZE`), so the process-wide
Open3D renderer is never resampled.

One module per notebook (``scenes``, ``closed``, ``redundancy`` with its 2-D toy
``toy2d``, ``synthesis``, ``incremental``, ``loop``, ``real``) and what they share
(``common``); notebooks use them as ``from real_mini.experiments import course as C``.
"""

from real_mini.data.dataset import most_novel_scan
from real_mini.experiments import paper
from real_mini.experiments.comparison import typical_scan
from real_mini.experiments.course.closed import (
    confidence_gap,
    failure_figure,
    method_scores,
    novel_confusion,
    score_table,
    val_threshold,
)
from real_mini.experiments.course.common import (
    CHECKPOINTS,
    LIVE_RECIPES,
    RANKING_SIZES,
    RENDER_SIZE,
    REPO,
    TINY_SIZES,
    WORK,
    check_lesson,
    committed_results,
    course_model,
    model_card,
    ranking_world,
    shipped,
    shipped_training,
    tiny_world,
    train_live,
)
from real_mini.experiments.course.incremental import (
    closed_predictions_figure,
    il_table,
    pseudo_label_figure,
    pseudo_label_sweep,
    synthetic_unknown_auroc,
    unknown_filter_report,
)
from real_mini.experiments.course.loop import (
    box_edges,
    discover_scan,
    discovery_figure,
    loop_plot,
    loop_strip,
    object_table,
)
from real_mini.experiments.course.real import (
    open_vs_closed_figure,
    real_model,
    real_results,
    real_root,
)
from real_mini.experiments.course.redundancy import describe_logits, fit_logits
from real_mini.experiments.course.scenes import render_views, scan_summary, side_by_side
from real_mini.experiments.course.synthesis import (
    closeup_figure,
    closeup_object,
    object_report,
    synthesis_figure,
    synthesize,
)

__all__ = [
    "CHECKPOINTS",
    "LIVE_RECIPES",
    "RANKING_SIZES",
    "RENDER_SIZE",
    "REPO",
    "TINY_SIZES",
    "WORK",
    "box_edges",
    "closed_predictions_figure",
    "closeup_figure",
    "closeup_object",
    "check_lesson",
    "committed_results",
    "confidence_gap",
    "course_model",
    "describe_logits",
    "discover_scan",
    "discovery_figure",
    "failure_figure",
    "fit_logits",
    "il_table",
    "loop_plot",
    "loop_strip",
    "method_scores",
    "model_card",
    "most_novel_scan",
    "novel_confusion",
    "object_report",
    "object_table",
    "open_vs_closed_figure",
    "paper",
    "pseudo_label_figure",
    "pseudo_label_sweep",
    "ranking_world",
    "real_model",
    "real_results",
    "real_root",
    "render_views",
    "scan_summary",
    "score_table",
    "shipped",
    "shipped_training",
    "side_by_side",
    "synthesis_figure",
    "synthesize",
    "synthetic_unknown_auroc",
    "tiny_world",
    "train_live",
    "typical_scan",
    "unknown_filter_report",
    "val_threshold",
]
