"""The training stages of REAL as small objects: which labels, which loss, what trains.

One :class:`Stage` per ``(stage, method)`` of a :class:`TrainConfig`; the
trainer reads these fields instead of branching on names:

=====================  ===========  =====  =========  =======  ===========  ==========
stage                  labels       loss   synthesis  teacher  BatchNorm    trains
=====================  ===========  =====  =========  =======  ===========  ==========
closed (M_c, Eq. 1)    closed       ce     -          -        precise      all
upper (Tab. 1)         upper        ce     -          -        precise      all
open (M_o, Eq. 8)      closed       oseg   yes        -        keep         all
incremental/real       pseudo       oseg   yes        labels   keep         all
incremental/finetune   incremental  ce     -          -        keep         all
incremental/feature    incremental  ce     -          -        frozen       promoted
incremental/lwf        incremental  lwf    -          distils  keep         all
=====================  ===========  =====  =========  =======  ===========  ==========

* labels: the :func:`~real_mini.data.dataset.model_labels` view; ``pseudo`` is
  the incremental view with the teacher's pseudo labels merged in (Eq. 12-13);
* loss: CE (+ Lovász) of the closed-set logits, L_cal + λ_syn L_syn over the
  open-set logits (Eq. 8 / Eq. 11), or CE + LwF distillation;
* BatchNorm: ``precise`` recomputes the statistics after the last epoch
  (``precise_bn``), ``keep`` normalises with the init model's (``freeze_bn``),
  ``frozen`` keeps the whole backbone in eval mode;
* trains: every parameter, or only the promoted RC rows (Feature extraction).
"""

from __future__ import annotations

from dataclasses import dataclass

from real_mini.data.taxonomy import Split
from real_mini.training.config import TrainConfig


@dataclass(frozen=True)
class Stage:
    name: str
    labels: str  # closed | upper | incremental | pseudo
    loss: str  # ce | oseg | lwf
    synthesis: bool  # rescaled objects become unknowns (Sec. 4.2)
    batchnorm: str  # precise | keep | frozen
    trains: str = "all"  # all | promoted
    lr: float = 1e-3  # default learning rate: fine-tuning (the paper's Adam 1e-3)

    @property
    def uses_teacher(self) -> bool:
        """Whether the frozen previous model runs during training or before it."""
        return self.labels == "pseudo" or self.loss == "lwf"

    def label_view(self) -> str:
        """The ``model_labels`` view of the stage's ground truth."""
        return "incremental" if self.labels == "pseudo" else self.labels

    def synthesizes(self, cfg: TrainConfig, split: Split) -> bool:
        """L_syn this run: at an IL step that leaves no novel class unknown only with
        ``syn_at_last_step`` (docs/decisions.md, "IL loss")."""
        if not self.synthesis or cfg.syn.mode == "none":
            return False
        last = self.labels == "pseudo" and cfg.il.step >= len(split.novel)
        return not last or cfg.il.syn_at_last_step

    def num_label_ids(self, cfg: TrainConfig, split: Split) -> int:
        """Model ids the stage's labels use: unknown, the old classes, and the novel ones."""
        novel = {"upper": len(split.novel), "incremental": cfg.il.step, "pseudo": cfg.il.step}
        return 1 + split.num_old + novel.get(self.labels, 0)


STAGES = {
    "closed": Stage("closed", "closed", "ce", False, "precise", lr=4e-3),
    "upper": Stage("upper", "upper", "ce", False, "precise", lr=4e-3),
    "open": Stage("open", "closed", "oseg", True, "keep"),
    "incremental/real": Stage("incremental/real", "pseudo", "oseg", True, "keep"),
    "incremental/finetune": Stage("incremental/finetune", "incremental", "ce", False, "keep"),
    "incremental/feature": Stage("incremental/feature", "incremental", "ce", False, "frozen",
                                 trains="promoted"),
    "incremental/lwf": Stage("incremental/lwf", "incremental", "lwf", False, "keep"),
}


def stage_of(cfg: TrainConfig) -> Stage:
    """The :class:`Stage` of a config (its ``stage`` and, for incremental learning, ``method``)."""
    return STAGES[f"incremental/{cfg.il.method}" if cfg.stage == "incremental" else cfg.stage]
