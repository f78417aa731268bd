"""Incremental learning M_o -> M_i (paper Sec. 4.3): pseudo labels and the IL baselines.

In an incremental step only the newly introduced classes are labelled. REAL
keeps the old classes alive with **pseudo labels** (Eq. 12-13): the previous
model's prediction on every point the step's annotation leaves unlabelled
(except the data set's own void points), merged with the ground truth of the
new classes (which always wins).
The merged labels then drive the same losses as OSeg (Eq. 11: L_cal + λ_syn
L_syn), so M_i stays open-set.

Decisions (docs/decisions.md, "Training"):

* pseudo labels are the previous model's closed-set prediction (Eq. 13: Eq. 9
  for M_o, Eq. 14 for an earlier M_i) on every point. Two filters are options,
  both measured and off by default: the **unknown filter** (no label where the
  teacher's unknown score reaches its own λ_th, Eq. 10: the point may belong to
  a later novel class) and a **confidence threshold** (max closed-set softmax). On the nuScenes
  world the unknown filter dropped 48 % of the car, bus and truck labels at a
  precision of 10 % (the RCs, trained on rescaled cars, fire on real ones too):
  IL step 1 reached mIoU_old 43.6 / barrier 20 with it, 45.2 / 37 without
  (40-scan val split). The reference code's open-set argmax (Eq. 2) is
  worse still: it left 83 % of the car points without a label;
* **from the second IL step on** (a teacher that learned from pseudo labels
  itself) they are shifted by per-class offsets fitted on the labelled val
  split (:func:`calibration_offsets`, ``calibrate_il_teacher``): the sequential
  run then climbs at every step;
* points that are void in the data set's own annotation stay void;
* the baselines the reference code lacks: **Finetune** (only the new labels,
  whole network: it forgets), **Feature extraction** (frozen f and old
  classifiers, only the promoted RC learns), **LwF** (new labels + knowledge
  distillation of the previous model's closed-set outputs, temperature T and
  weight λ_lwf, Li & Hoiem 2017).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from real_mini.data.dataset import model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.errors import ConfigError
from real_mini.evaluation.metrics import confusion_matrix, miou
from real_mini.model.network import RealNet

IL_METHODS = ("real", "finetune", "feature", "lwf")


def merge_pseudo_labels(
    given: np.ndarray, predicted: np.ndarray, confidence: np.ndarray, void: np.ndarray,
    threshold: float | None = None,
) -> np.ndarray:
    """Eq. 12: Y_nm = pY_old ∪ Y_nv, in model ids.

    ``given`` holds the new classes' ground truth (IGNORE elsewhere),
    ``predicted`` / ``confidence`` the previous model's argmax and its
    probability, ``void`` the points the data set itself leaves unlabelled.
    """
    pseudo = np.where(predicted == UNKNOWN, IGNORE, predicted)
    if threshold is not None:
        pseudo = np.where(confidence >= threshold, pseudo, IGNORE)
    merged = np.where(given != IGNORE, given, pseudo)
    return np.where(void, IGNORE, merged).astype(np.int64)


def void_mask(scan: Scan, split: Split) -> np.ndarray:
    """Points whose annotation is 'unlabelled' in the data set (training id 0)."""
    if scan.semantic is None:
        return np.ones(len(scan), bool)
    return split.taxonomy.lut()[scan.semantic] <= 0


@torch.no_grad()
def pseudo_labels(
    teacher: RealNet, scan: Scan, split: Split, step: int, known: int,
    threshold: float | None = None, device: str = "cpu", given: np.ndarray | None = None,
    unknown_threshold: float | None = None, logit_shift: torch.Tensor | None = None,
) -> np.ndarray:
    """Eq. 12-13 for one scan: previous model's labels (pY_old = M_o(P), Eq. 13) + the new
    classes' GT.

    ``given`` replaces the new classes' ground truth (e.g. labels of the
    discovered objects only, :mod:`real_mini.evaluation.discovery`);
    ``unknown_threshold`` is the teacher's λ_th (Eq. 10), None keeps every point;
    ``logit_shift`` (one value per closed-set column) is added to the teacher's
    closed-set logits first: the offsets of :func:`fit_logit_offsets`.
    """
    out, _, _ = teacher.forward_scan(scan.points, device)
    closed = teacher.logits_closed(out)
    if logit_shift is not None:
        closed = closed + logit_shift.to(closed.device, closed.dtype)
    conf, pred = F.softmax(closed, 1).max(1)
    pred = pred + 1  # closed column c is model id c + 1
    if unknown_threshold is not None and out.redundant is not None:
        unknown = F.softmax(teacher.logits_open(out), 1)[:, UNKNOWN]
        pred = torch.where(unknown >= unknown_threshold, UNKNOWN, pred)
    if given is None:
        given = model_labels(scan, split, "incremental", step=step, known=known)
    return merge_pseudo_labels(given, pred.cpu().numpy(), conf.cpu().numpy(),
                               void_mask(scan, split), threshold)


def fit_logit_offsets(logits: np.ndarray, target: np.ndarray, grid: np.ndarray | None = None,
                      sweeps: int = 2) -> np.ndarray:
    """Per-class offsets b that maximise the mIoU of argmax(logits + b) on labelled points.

    Bias calibration of the teacher before it writes pseudo labels: ``logits``
    (N, K) are its closed-set logits on the val split, ``target`` (N,) the
    column of each point's true class. Coordinate ascent over the classes, one
    grid value at a time, keeping only changes that raise the mIoU (over the
    classes present in ``target``; absent classes keep 0), so the result never
    scores below b = 0. What it was measured to do, for M_o and for IL teachers:
    :func:`calibration_offsets`.
    """
    grid = np.linspace(-2.0, 2.0, 9) if grid is None else grid
    k = logits.shape[1]
    present = np.flatnonzero(np.bincount(target, minlength=k)).tolist()

    def score_of(b: np.ndarray) -> float:
        return miou(confusion_matrix(target, (logits + b).argmax(1), k), present)

    best = np.zeros(k)
    score = score_of(best)
    for _ in range(sweeps):
        # absent classes keep 0: pushing one down only removes its false positives on
        # val, a gain that says nothing about the points it will label
        for c in present:
            for value in grid:
                trial = best.copy()
                trial[c] = value
                s = score_of(trial)
                if s > score + 1e-9:
                    best, score = trial, s
    return best


@torch.no_grad()
def calibration_offsets(teacher: RealNet, val, split: Split, device: str = "cpu"
                        ) -> torch.Tensor:
    """:func:`fit_logit_offsets` for ``teacher`` on the labelled val scans (its known classes).

    By default (``calibrate_il_teacher``) only for a teacher that is itself an IL
    model, i.e. from the second sequential step on. Such a teacher learned every
    class from the pseudo labels of a class-weighted model, and its lean grows at
    each step: the step-1 model of the nuScenes world labels four times as many
    train points barrier as there are. M_o learned from ground truth, so a step
    from M_o (Tab. 3 / Tab. 4) is unchanged: calibrating M_o too cost the KITTI
    world its new class (val mIoU_novel 17.2 -> 13.3). Sequential run on a
    40-scan val world (16 epochs, mIoU over 16 classes after steps 1-4, step 1
    shared): seed 0 35.5, 36.3, 37.2, 37.7 against 35.5, 35.8, 36.0, 35.9
    without; seed 1 35.6, 35.9, 37.1, 37.5 against 35.6, 35.6, 35.9, 35.2.
    Offsets only for the classes learned in IL steps (M_c's kept 0) gained less:
    36.3 and 35.9 after step 4.
    """
    known = teacher.config.num_promoted
    logits, target = [], []
    for i in range(len(val)):
        t = model_labels(val[i], split, "eval", step=known)
        keep = t > 0  # void and the classes still unknown to the teacher are left out
        out, _, _ = teacher.forward_scan(val[i].points, device)
        logits.append(teacher.logits_closed(out)[torch.from_numpy(keep).to(device)].cpu())
        target.append(t[keep] - 1)
    target = np.concatenate(target)
    if len(target) == 0:
        raise ConfigError("the val split has no labelled point of the teacher's known classes "
                          "to fit the pseudo-label offsets of the IL teacher on "
                          "(--no-calibrate-il-teacher skips them)")
    b = fit_logit_offsets(torch.cat(logits).numpy(), target)
    return torch.tensor(b, dtype=torch.float32)


def lwf_loss(
    student_old: torch.Tensor, teacher_old: torch.Tensor, temperature: float = 2.0
) -> torch.Tensor:
    """Knowledge distillation of LwF: T² · KL(softmax(teacher/T) || softmax(student/T))."""
    t = temperature
    return F.kl_div(F.log_softmax(student_old / t, 1), F.log_softmax(teacher_old / t, 1),
                    log_target=True, reduction="batchmean") * t * t


def freeze_for_feature_extraction(model: RealNet, new_rcs: list[int]) -> list[torch.nn.Parameter]:
    """Feature extraction baseline: everything frozen but the promoted RCs' rows.

    Returns the parameters to optimise; a gradient hook zeroes the other RC
    rows so that the RCs still scoring the unknown do not move either.
    """
    for p in model.parameters():
        p.requires_grad_(False)
    rc = model.head.redundant
    keep = torch.zeros(rc.out_features, 1)
    keep[new_rcs] = 1.0
    rc.weight.requires_grad_(True)
    rc.bias.requires_grad_(True)
    rc.weight.register_hook(lambda g: g * keep.to(g.device))
    rc.bias.register_hook(lambda g: g * keep[:, 0].to(g.device))
    return [rc.weight, rc.bias]
