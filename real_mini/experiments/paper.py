"""The paper's published numbers (ECCV 2022, Sec. 5), for side-by-side comparisons.

Copied once from the tables of ``../shared/paper/`` so that the course and the docs
quote them from one place instead of typing them. The paper trains Cylinder3D on the
whole real data sets on GPUs; real-mini's numbers come from its synthetic worlds (and a
few real scans) with a small range-image network, so the two can agree in orderings,
not in values.

Every value is a percentage. Tab. 1 is reported on the validation sets only.
"""

from __future__ import annotations

#: Tab. 1, open-set semantic segmentation (validation set): AUPR, AUROC, mIoU_old.
TAB1: dict[str, dict[str, dict[str, float]]] = {
    "semantickitti": {
        "Closed-set": {"aupr": 0.0, "auroc": 0.0, "miou_old": 58.0},
        "Upper bound": {"aupr": 73.6, "auroc": 97.1, "miou_old": 63.5},
        "MSP": {"aupr": 6.7, "auroc": 74.0, "miou_old": 58.0},
        "MaxLogit": {"aupr": 7.6, "auroc": 70.5, "miou_old": 58.0},
        "MC-Dropout": {"aupr": 7.4, "auroc": 74.7, "miou_old": 58.0},
        "REAL": {"aupr": 20.8, "auroc": 84.9, "miou_old": 57.8},
    },
    "nuscenes": {
        "Closed-set": {"aupr": 0.0, "auroc": 0.0, "miou_old": 58.7},
        "Upper bound": {"aupr": 86.1, "auroc": 99.3, "miou_old": 73.8},
        "MSP": {"aupr": 4.3, "auroc": 76.7, "miou_old": 58.7},
        "MaxLogit": {"aupr": 8.3, "auroc": 79.4, "miou_old": 58.7},
        "MC-Dropout": {"aupr": 14.9, "auroc": 82.6, "miou_old": 58.7},
        "REAL": {"aupr": 21.2, "auroc": 84.5, "miou_old": 56.8},
    },
}


def _il(rows: dict[str, tuple[float, ...]]) -> dict[str, dict[str, dict[str, float]]]:
    """(val mIoU, mIoU_novel, mIoU_old, test mIoU, mIoU_novel, mIoU_old) per method ->
    ``{split: {method: {metric: value}}}``."""
    keys = ("miou", "miou_novel", "miou_old")
    return {split: {m: dict(zip(keys, v[3 * k: 3 * k + 3], strict=True)) for m, v in rows.items()}
            for k, split in enumerate(("val", "test"))}


#: Tab. 3, incremental learning on SemanticKITTI 18 + 1 (other-vehicle).
TAB3 = _il({
    "Closed-set": (58.0, 0.0, 61.2, 61.8, 0.0, 65.3),
    "Upper bound": (63.5, 44.1, 64.6, 62.2, 40.1, 63.5),
    "Finetune": (0.0, 0.5, 0.0, 0.0, 0.0, 0.0),
    "Feature extraction": (6.8, 0.6, 7.1, 6.9, 0.4, 7.3),
    "LwF": (21.6, 1.7, 22.7, 20.2, 0.9, 21.3),
    "REAL": (64.3, 51.5, 65.0, 61.1, 25.3, 63.1),
})

#: Tab. 4, incremental learning on nuScenes 12 + 4 (barrier, construction-vehicle,
#: traffic-cone, trailer).
TAB4 = _il({
    "Closed-set": (58.7, 0.0, 78.3, 55.8, 0.0, 74.4),
    "Upper bound": (73.8, 62.5, 77.6, 73.8, 70.4, 74.8),
    "Finetune": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "Feature extraction": (5.5, 2.1, 6.6, 5.3, 1.9, 6.4),
    "LwF": (6.1, 2.4, 7.3, 5.6, 2.5, 6.6),
    "REAL": (74.9, 62.2, 79.1, 74.2, 71.9, 75.0),
})
