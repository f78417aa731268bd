"""Unknown object synthesis (paper Sec. 4.2, input of Eq. 4).

Instances of the classes K_syn are picked with probability p_syn and resized
around their centre by a factor from U[0.25, 0.5] or U[1.5, 3] (each range
with probability 1/2); their points become the unknown class. Vectorised over
instances: only the K_syn points are touched, so a 120k-point scan costs well
under a millisecond.

Decisions against the reference code (docs/decisions.md, "Training"):

* instances are selected by their full-width instance id (the reference
  truncated ids to 8 bits, which merges objects);
* ``mode="plain"`` scales x, y and z around the point mean, as the paper and
  the reference code do (shrunk objects float, grown ones sink into the road);
  ``mode="ground"`` scales z around the object's lowest point instead, so the
  resized object keeps standing on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real_mini.data.taxonomy import UNKNOWN
from real_mini.errors import ConfigError

SHRINK = (0.25, 0.5)
GROW = (1.5, 3.0)
MODES = ("plain", "ground")


@dataclass
class Synthesis:
    points: np.ndarray  # (N, 4) float32, resized objects in place
    labels: np.ndarray  # (N,) int64 model ids, synthesized points set to UNKNOWN
    mask: np.ndarray  # (N,) bool: P_syn
    scales: np.ndarray  # (k,) factor of each synthesized instance


def synthesize_unknowns(
    points: np.ndarray,
    labels: np.ndarray,
    instance: np.ndarray,
    syn_classes: list[int] | np.ndarray,
    rng: np.random.Generator,
    p_syn: float = 0.5,
    min_points: int = 20,
    mode: str = "plain",
) -> Synthesis:
    """Resize random K_syn instances into pseudo-unknown objects.

    ``labels`` are model ids and ``syn_classes`` the model ids of K_syn;
    instances with fewer than ``min_points`` points are never picked (too few
    points to keep an object's shape).
    """
    if mode not in MODES:
        raise ConfigError(f"synthesis mode {mode!r} unknown; use one of {MODES}")
    if not 0.0 <= p_syn <= 1.0:
        raise ConfigError(f"p_syn must be in [0, 1], got {p_syn}")
    cand = np.flatnonzero(np.isin(labels, syn_classes) & (instance > 0))
    empty = Synthesis(points, labels, np.zeros(len(labels), bool), np.zeros(0, np.float32))
    if cand.size == 0:
        return empty
    ids, inv, counts = np.unique(instance[cand], return_inverse=True, return_counts=True)
    picked = (rng.random(ids.size) < p_syn) & (counts >= min_points)
    if not picked.any():
        return empty
    grow = rng.random(ids.size) < 0.5
    lo = np.where(grow, GROW[0], SHRINK[0])
    hi = np.where(grow, GROW[1], SHRINK[1])
    scale = (lo + (hi - lo) * rng.random(ids.size)).astype(np.float32)

    sel = picked[inv]
    idx, inst = cand[sel], inv[sel]
    xyz = points[idx, :3].astype(np.float64)
    n = np.bincount(inst, minlength=ids.size)[:, None].clip(min=1)
    centre = np.stack([np.bincount(inst, xyz[:, d], ids.size) for d in range(3)], 1) / n
    if mode == "ground":
        zmin = np.full(ids.size, np.inf)
        np.minimum.at(zmin, inst, xyz[:, 2])
        centre[:, 2] = zmin
    s = scale[inst][:, None]
    out = points.copy()
    out[idx, :3] = (centre[inst] + s * (xyz - centre[inst])).astype(np.float32)
    new_labels = labels.copy()
    new_labels[idx] = UNKNOWN
    mask = np.zeros(len(labels), bool)
    mask[idx] = True
    return Synthesis(out, new_labels, mask, scale[picked])
