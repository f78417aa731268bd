"""The IL teacher's pseudo labels for one step (Sec. 4.3, Eq. 12-13), with what they read.

REAL labels the old classes of every training scan with the previous model
M_{i-1} before the step trains (:func:`teacher_labels`). Around the core of
:func:`real_mini.training.incremental.pseudo_labels` this module decides the
options that read the labelled val split:

* the **unknown filter** (``pseudo_unknown_filter``): no pseudo label where the
  teacher's unknown score reaches its own λ_th (Eq. 10), picked on val;
* the **calibrated IL teacher** (``calibrate_il_teacher``): a teacher that is
  itself an IL model gets per-class offsets fitted on val
  (:func:`~real_mini.training.incremental.calibration_offsets`).

and it reads the step's ``novel_labels`` file (the open-world loop), which
replaces the ground truth of the new class.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from real_mini.data.dataset import LidarDataset, model_labels, open_dataset
from real_mini.data.labels import labels_fingerprint, load_labels
from real_mini.data.taxonomy import IGNORE, Split
from real_mini.errors import ConfigError, FormatError
from real_mini.evaluation.evaluate import pick_model_threshold
from real_mini.model.network import RealNet
from real_mini.progress import tqdm
from real_mini.training.config import TrainConfig
from real_mini.training.distributed import broadcast_from_rank0
from real_mini.training.incremental import calibration_offsets, pseudo_labels


def open_val(cfg: TrainConfig) -> tuple[LidarDataset | None, str]:
    """The labelled val split of ``cfg.data`` and "", or None and why it cannot be read."""
    try:
        return open_dataset(cfg.data, "val"), ""
    except (ConfigError, FormatError) as e:
        return None, str(e)


def calibrates(cfg: TrainConfig, known: int) -> bool:
    """Whether the pseudo labels of a teacher that knows ``known`` novel classes get
    val-fitted offsets."""
    return cfg.il.calibrate_il_teacher and known > 0


def reads_val(cfg: TrainConfig, known: int) -> bool:
    """Whether a REAL IL step from a teacher that knows ``known`` novel classes reads the
    val split (λ_th of the unknown filter, or the offsets of a calibrated teacher)."""
    return cfg.il.pseudo_unknown_filter or calibrates(cfg, known)


def _val_or_say(cfg: TrainConfig, without: str) -> LidarDataset | None:
    """The val split, or None after saying what the pseudo labels go without."""
    val, why = open_val(cfg)
    if val is None:
        tqdm.write(f"[incremental] no val split ({why}): pseudo labels {without}")
    return val


def teacher_threshold(teacher: RealNet, cfg: TrainConfig, split: Split) -> float | None:
    """The previous model's λ_th (Eq. 10) on the val split, for its pseudo labels; None
    (every point gets its closed-set label) when the data set has no labelled val split."""
    val = _val_or_say(cfg, "without the unknown filter")
    return None if val is None else pick_model_threshold(teacher, val, split, cfg.runtime.device)


def pseudo_logit_shift(teacher: RealNet, cfg: TrainConfig, split: Split
                       ) -> torch.Tensor | None:
    """What is added to the teacher's closed-set logits before they become pseudo labels:
    val-fitted offsets for a teacher that is itself an IL model (``calibrate_il_teacher``),
    or None."""
    if not calibrates(cfg, teacher.config.num_promoted):  # M_o has promoted no RC yet
        return None
    val = _val_or_say(cfg, "of the IL teacher not calibrated")
    return None if val is None else calibration_offsets(teacher, val, split, cfg.runtime.device)


def given_labels(cfg: TrainConfig, data: LidarDataset, n_scans: int
                 ) -> tuple[dict[int, np.ndarray], str | None]:
    """The ``novel_labels`` file of an incremental step, by scan index (empty without one),
    and the digest of the labels read (``labels_fingerprint``; None without a file)."""
    if not cfg.il.novel_labels:
        return {}, None
    table = load_labels(cfg.il.novel_labels)
    out = {}
    for i in range(n_scans):
        name = data.names()[i]
        if name not in table:
            raise ConfigError(f"{cfg.il.novel_labels}: no labels for scan {name!r}")
        if len(table[name]) != len(data[i]):
            raise ConfigError(f"{cfg.il.novel_labels}: scan {name!r} has {len(data[i])} points, "
                              f"the file gives {len(table[name])} labels")
        out[i] = table[name]
    return out, labels_fingerprint(table)


def pseudo_label_quality(scans, labels: list[np.ndarray], split: Split, step: int) -> dict:
    """How much of each scan the pseudo labels cover, and how often they are right."""
    covered = correct = total = 0
    for scan, lab in zip(scans, labels, strict=True):
        truth = model_labels(scan, split, "eval", step=step)
        valid = truth > 0
        total += int(valid.sum())
        has = valid & (lab != IGNORE)
        covered += int(has.sum())
        correct += int((lab[has] == truth[has]).sum())
    return {"coverage": round(covered / max(total, 1), 4),
            "accuracy": round(correct / max(covered, 1), 4)}


@dataclass
class TeacherLabels:
    """The merged labels of every training scan, and what they came from."""

    labels: dict[int, np.ndarray]
    meta: dict = field(default_factory=dict)  # stored in the checkpoint
    data: dict[str, str | None] = field(default_factory=dict)  # fingerprints of what it read


def teacher_labels(teacher: RealNet, cfg: TrainConfig, split: Split, data: LidarDataset,
                   n_scans: int, given: dict[int, np.ndarray]) -> TeacherLabels:
    """Eq. 12-13 on every training scan of a REAL IL step, computed once before it trains."""
    known = teacher.config.num_promoted
    th = teacher_threshold(teacher, cfg, split) if cfg.il.pseudo_unknown_filter else None
    shift = broadcast_from_rank0(pseudo_logit_shift(teacher, cfg, split), cfg.runtime.device)
    out = TeacherLabels({}, {"teacher_threshold": th,
                             "pseudo_logit_shift": None if shift is None else shift.tolist()})
    if reads_val(cfg, known):  # None: unreadable, so a val split added later retrains it
        val, _ = open_val(cfg)
        out.data["val"] = None if val is None else val.fingerprint()
    for i in tqdm(range(n_scans), desc="pseudo labels", leave=False):
        out.labels[i] = pseudo_labels(teacher, data[i], split, cfg.il.step, known,
                                      cfg.il.pseudo_threshold, cfg.runtime.device, given.get(i),
                                      th, shift)
    quality = pseudo_label_quality([data[i] for i in range(n_scans)],
                                   [out.labels[i] for i in range(n_scans)], split, cfg.il.step)
    out.meta["pseudo_label_quality"] = quality
    tqdm.write(f"[incremental] pseudo labels: {quality}")
    return out
