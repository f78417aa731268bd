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
    instances: np.ndarray  # (k,) their instance ids, in the order of ``scales``


def synthesize_unknowns(
    points: np.ndarray,
    labels: np.ndarray,
    instance: np.ndarray,
    syn_classes: list[int] | np.ndarray,
    rng: np.random.Generator,
    p_syn: float = 0.5,
    min_points: int = 20,
    mode: str = "plain",
    shrink: tuple[float, float] = SHRINK,
    grow: tuple[float, float] = GROW,
) -> Synthesis:
    """Resize random K_syn instances into pseudo-unknown objects.

    ``labels`` are model ids and ``syn_classes`` the model ids of K_syn;
    instances with fewer than ``min_points`` points are never picked (too few
    points to keep an object's shape). ``shrink`` and ``grow`` are the two
    ranges of the factor (the paper's by default).
    """
    if mode not in MODES:
        raise ConfigError(f"synthesis mode {mode!r} unknown; use one of {MODES}")
    if not 0.0 <= p_syn <= 1.0:
        raise ConfigError(f"p_syn must be in [0, 1], got {p_syn}")
    for name, (lo, hi) in (("shrink", shrink), ("grow", grow)):
        if not 0.0 < lo <= hi:
            raise ConfigError(f"{name} range must be 0 < low <= high, got ({lo}, {hi})")
    cand = np.flatnonzero(np.isin(labels, syn_classes) & (instance > 0))
    empty = Synthesis(points, labels, np.zeros(len(labels), bool), np.zeros(0, np.float32),
                      np.zeros(0, np.int64))
    if cand.size == 0:
        return empty
    ids, inv, counts = np.unique(instance[cand], return_inverse=True, return_counts=True)
    picked = (rng.random(ids.size) < p_syn) & (counts >= min_points)
    if not picked.any():
        return empty
    is_grow = rng.random(ids.size) < 0.5
    lo = np.where(is_grow, grow[0], shrink[0])
    hi = np.where(is_grow, grow[1], shrink[1])
    scale = (lo + (hi - lo) * rng.random(ids.size)).astype(np.float32)

    sel = picked[inv]
    out = resize_objects(points, cand[sel], inv[sel], scale, mode)
    new_labels = labels.copy()
    new_labels[cand[sel]] = UNKNOWN
    mask = np.zeros(len(labels), bool)
    mask[cand[sel]] = True
    return Synthesis(out, new_labels, mask, scale[picked], ids[picked].astype(np.int64))


def resize_objects(points: np.ndarray, idx: np.ndarray, group: np.ndarray, scale: np.ndarray,
                   mode: str = "plain") -> np.ndarray:
    """Scale each object's points about its centre; returns a copy of ``points``.

    ``idx`` are the points to move, ``group`` (same length) the object of each
    (0..k-1) and ``scale`` (k,) its factor. ``mode="plain"`` scales about the
    point mean, ``"ground"`` about the mean footprint at the lowest point, so
    the object keeps touching the ground.
    """
    if mode not in MODES:
        raise ConfigError(f"synthesis mode {mode!r} unknown; use one of {MODES}")
    k = len(scale)
    xyz = points[idx, :3].astype(np.float64)
    n = np.bincount(group, minlength=k)[:, None].clip(min=1)
    centre = np.stack([np.bincount(group, xyz[:, d], k) for d in range(3)], 1) / n
    if mode == "ground":
        zmin = np.full(k, np.inf)
        np.minimum.at(zmin, group, xyz[:, 2])
        centre[:, 2] = zmin
    s = np.asarray(scale)[group][:, None]
    out = points.copy()
    out[idx, :3] = (centre[group] + s * (xyz - centre[group])).astype(np.float32)
    return out
