"""The open-world loop beyond the paper: find unknown objects, have them labelled, learn them.

1. the open-set model flags points as unknown (Eq. 10);
2. :func:`discover_unknowns` groups the flagged points into objects with
   Open3D's DBSCAN and gives each a box;
3. :func:`simulate_annotator` plays the human: it looks only at the
   discovered objects and labels the ground-truth instances they hit, if they
   belong to the class being introduced;
4. incremental learning then trains on those labels
   (``Incremental(novel_labels=...)`` of its ``TrainConfig``) instead of all novel labels, as the
   paper assumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real_mini.data.dataset import model_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split


@dataclass
class UnknownObject:
    indices: np.ndarray  # point indices in the scan
    box_min: np.ndarray  # axis-aligned box, metres
    box_max: np.ndarray
    score: float  # mean unknown score of its points

    @property
    def centroid(self) -> np.ndarray:
        return (self.box_min + self.box_max) / 2

    @property
    def size(self) -> np.ndarray:
        return self.box_max - self.box_min


def discover_unknowns(
    xyz: np.ndarray, flagged: np.ndarray, score: np.ndarray | None = None,
    eps: float = 0.8, min_points: int = 15,
) -> list[UnknownObject]:
    """DBSCAN (Open3D) over the flagged points; clusters are the discovered objects."""
    import open3d as o3d

    idx = np.flatnonzero(flagged)
    if idx.size < min_points:
        return []
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[idx].astype(np.float64)))
    cluster = np.asarray(pcd.cluster_dbscan(eps=eps, min_points=min_points))
    objects = []
    for c in range(int(cluster.max(initial=-1)) + 1):
        members = idx[cluster == c]
        pts = xyz[members]
        s = float(score[members].mean()) if score is not None else 1.0
        objects.append(UnknownObject(members, pts.min(0), pts.max(0), s))
    return sorted(objects, key=lambda o: -len(o.indices))


def simulate_annotator(
    scan: Scan, objects: list[UnknownObject], split: Split, step: int, known: int | None = None,
    min_share: float = 0.5,
) -> np.ndarray:
    """Labels a human would give after looking at the discovered objects only.

    For every object whose points are mostly (``min_share``) of a class being
    introduced at ``step``, all points of the ground-truth instances it
    touches get that class; everything else stays IGNORE.
    """
    given = model_labels(scan, split, "incremental", step=step, known=known)
    out = np.full(len(scan), IGNORE, dtype=np.int64)
    instance = scan.instance if scan.instance is not None else np.zeros(len(scan), np.uint32)
    for obj in objects:
        lab = given[obj.indices]
        lab = lab[lab != IGNORE]
        if lab.size < min_share * len(obj.indices):
            continue
        cls = np.bincount(lab).argmax()
        hit = np.unique(instance[obj.indices][given[obj.indices] == cls])
        hit = hit[hit > 0]
        mask = np.isin(instance, hit) & (given == cls) if hit.size else np.zeros(len(scan), bool)
        mask[obj.indices[given[obj.indices] == cls]] = True
        out[mask] = cls
    return out


def discovery_recall(
    scan: Scan, objects: list[UnknownObject], split: Split, known: int = 0
) -> dict:
    """Novel instances of the classes still unknown (after ``known`` learned ones) that a
    discovered object touches, and how many objects are mostly something else."""
    truth = model_labels(scan, split, "eval", step=known)
    novel = truth == UNKNOWN
    instance = scan.instance if scan.instance is not None else np.zeros(len(scan), np.uint32)
    all_inst = set(np.unique(instance[novel & (instance > 0)]).tolist())
    touched: set[int] = set()
    for obj in objects:
        touched |= set(np.unique(instance[obj.indices][novel[obj.indices]]).tolist())
    touched.discard(0)
    return {"novel_objects": len(all_inst), "found": len(touched & all_inst),
            "objects": len(objects),
            "false_objects": sum(1 for o in objects if not novel[o.indices].mean() >= 0.5)}
