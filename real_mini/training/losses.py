"""Losses of REAL (paper Sec. 4.2-4.3), on logits in model-id order (Eq. 2 / Eq. 3).

Class weights: street scans are dominated by road, building and vegetation,
so like Cylinder3D's training the cross-entropy terms take per-class weights
(:func:`class_weights`: inverse square root of the class frequency); without
them the small classes (person, pole, bicycle) were never predicted (measured:
IoU 0 on the KITTI world after 16 epochs).

``logits`` is (N, 1 + C [+ n]): column 0 is the unknown class. ``target``
holds model ids; :data:`IGNORE` points contribute nothing.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from real_mini.data.taxonomy import IGNORE, UNKNOWN


def synthesis_loss(logits: torch.Tensor, syn_mask: torch.Tensor) -> torch.Tensor:
    """Eq. 4: L_syn = CE(M(P_syn), 0): synthesized points toward the unknown class."""
    if not syn_mask.any():
        return logits.sum() * 0.0
    target = torch.full((int(syn_mask.sum()),), UNKNOWN, dtype=torch.long, device=logits.device)
    return F.cross_entropy(logits[syn_mask], target)


def calibration_loss(
    logits: torch.Tensor, target: torch.Tensor, lambda_cal: float = 0.1,
    weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 5-7: L_cal = CE(M(P_nm), Y_nm) + λ_cal · CE(M(P_nm) \\ Y_nm, 0).

    The second term removes the ground-truth logit (set to -inf, as the
    reference code's -1e9) and asks the unknown to win among the rest, so the
    unknown ends up second (Sec. 4.2). Only points with a known label (not
    void, not synthesized/unknown) take part. ``weight`` (per model id) are
    class weights of the L_ori term, as in the closed-set training; the L_uk
    term always targets the unknown and stays unweighted. Returns (L_cal, L_ori, L_uk).
    """
    known = (target != IGNORE) & (target != UNKNOWN)
    if not known.any():
        zero = logits.sum() * 0.0
        return zero, zero, zero
    lg, tg = logits[known], target[known]
    w = None if weight is None else weight[: lg.shape[1]]
    l_ori = F.cross_entropy(lg, tg, weight=w)
    removed = lg.scatter(1, tg[:, None], float("-inf"))
    l_uk = F.cross_entropy(removed, torch.full_like(tg, UNKNOWN))
    return l_ori + lambda_cal * l_uk, l_ori, l_uk


def oseg_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    syn_mask: torch.Tensor,
    lambda_cal: float = 0.1,
    lambda_syn: float = 1.0,
    weight: torch.Tensor | None = None,
    lovasz: float = 0.0,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 8 (and Eq. 11 for IL with pseudo labels): L = L_cal + λ_syn · L_syn.

    Synthesized points are left out of L_cal (their target is already
    UNKNOWN, which :func:`calibration_loss` skips). ``lovasz`` > 0 adds that
    weight x Lovász-softmax over the closed-set columns (Eq. 14's prediction)
    of the known points, the term Cylinder3D adds to its CE.
    """
    l_cal, l_ori, l_uk = calibration_loss(logits, target, lambda_cal, weight)
    l_syn = synthesis_loss(logits, syn_mask)
    total = l_cal + lambda_syn * l_syn
    parts = {"loss": 0.0, "l_ori": l_ori.item(), "l_uk": l_uk.item(), "l_syn": l_syn.item()}
    if lovasz > 0:
        known = (target != IGNORE) & (target != UNKNOWN)
        lz = lovasz_softmax(F.softmax(logits[known, 1:], 1), target[known] - 1)
        total = total + lovasz * lz
        parts["lovasz"] = lz.item()
    parts["loss"] = total.item()
    return total, parts


def closed_loss(
    logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None,
    lovasz: float = 0.0,
) -> tuple[torch.Tensor, dict]:
    """Cross-entropy of a closed-set model (+ ``lovasz`` x Lovász-softmax, as Cylinder3D);
    ``logits`` are (N, C) for model ids 1..C.

    ``weight`` is indexed by model id (entry 0, the unknown, is unused here).
    """
    t = torch.where(target == IGNORE, target, target - 1)
    valid = t >= 0
    if not valid.any():
        return logits.sum() * 0.0, {"loss": 0.0}
    w = None if weight is None else weight[1 : 1 + logits.shape[1]]
    loss = F.cross_entropy(logits[valid], t[valid], weight=w)
    if lovasz <= 0:
        return loss, {"loss": loss.item()}
    lz = lovasz_softmax(F.softmax(logits[valid], 1), t[valid])
    total = loss + lovasz * lz
    return total, {"loss": total.item(), "ce": loss.item(), "lovasz": lz.item()}


def lovasz_softmax(probs: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Lovász-softmax (Berman et al., CVPR 2018), the second term of Cylinder3D's loss.

    A convex surrogate of 1 - IoU per class: sort each class's errors |fg - p|
    in decreasing order and weight them by the discrete gradient of the
    Jaccard loss along that order. On hard (one-hot) probabilities it equals
    the mean over present classes of 1 - IoU exactly (tested against
    scikit-learn). ``probs`` is (N, K) softmax output, ``target`` holds column
    indices (IGNORE skipped). Classes absent from ``target`` are left out.
    """
    valid = target != IGNORE
    probs, target = probs[valid], target[valid]
    if target.numel() == 0:
        return probs.sum() * 0.0
    fg = F.one_hot(target, probs.shape[1]).to(probs.dtype)
    present = fg.sum(0) > 0
    fg, probs = fg[:, present], probs[:, present]
    errors, order = (fg - probs).abs().sort(0, descending=True)
    fg_sorted = fg.gather(0, order)
    total = fg_sorted.sum(0)
    intersection = total - fg_sorted.cumsum(0)
    union = total + (1.0 - fg_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    grad = torch.cat([jaccard[:1], jaccard[1:] - jaccard[:-1]], 0)
    return (errors * grad).sum(0).mean()


def class_weights(labels: list, num_ids: int, power: float = 0.5) -> torch.Tensor:
    """Per model id: (frequency / max frequency) ** -power, 1 for absent ids, capped at 50.

    ``labels`` are arrays of model ids (IGNORE skipped); ``num_ids`` = 1 + C + n.
    """
    import numpy as np

    counts = np.zeros(num_ids, np.float64)
    for lab in labels:
        lab = np.asarray(lab)
        counts += np.bincount(lab[lab >= 0], minlength=num_ids)[:num_ids]
    w = np.ones(num_ids)
    present = counts > 0
    if present.any():
        w[present] = np.minimum((counts[present] / counts.max()) ** -power, 50.0)
    return torch.tensor(w, dtype=torch.float32)
