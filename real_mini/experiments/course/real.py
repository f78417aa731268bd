"""Notebook 7, on real LiDAR: the real SemanticKITTI scans, the models trained on them, and
the committed results of ``real-mini real`` (:mod:`real_mini.experiments.real`).

The real scans are never in the repository (CC BY-NC-SA): :func:`real_root` finds
``../shared/real_scans/semantickitti_mini`` beside the repository, or the root that
``$REAL_MINI_REAL_ROOT`` names, and returns None when there is none.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from real_mini.data.dataset import open_dataset
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import get_split
from real_mini.experiments.course.common import CHECKPOINTS, REPO
from real_mini.model.network import RealNet, load_checkpoint, read_checkpoint

#: where ``real-mini real`` writes the study that the notebook quotes
RESULTS = REPO / "docs" / "results" / "real" / "real.json"
#: the shipped models trained on the real mini set (its licence: REAL_LICENCE beside them)
REAL_MODELS = {"closed": "semantickitti_mini_closed.pt", "open": "semantickitti_mini_open.pt"}


def real_root() -> Path | None:
    """The real SemanticKITTI root of the course, or None when it is absent."""
    env = os.environ.get("REAL_MINI_REAL_ROOT")
    root = Path(env) if env else REPO.parent / "shared" / "real_scans" / "semantickitti_mini"
    return root if (root / "sequences").is_dir() else None


def real_model(name: str) -> tuple[RealNet, Path]:
    """M_c (``closed``) or M_o (``open``) trained by ``real-mini real`` on the real scans."""
    path = CHECKPOINTS / REAL_MODELS[name]
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not shipped; `real-mini real --data ROOT --out "
                                "runs/real` trains it and `real-mini ship --results runs/real` "
                                "copies it here")
    return load_checkpoint(path, split=get_split("kitti"))[0], path


def real_results() -> dict:
    """The committed study (``docs/results/real/real.json``)."""
    if not RESULTS.is_file():
        raise FileNotFoundError(f"{RESULTS}: not committed; `real-mini real` writes it")
    return json.loads(RESULTS.read_text())


def real_split_sizes() -> dict[str, int] | None:
    """Scans per split of the real study: from its result, else from the real root."""
    if RESULTS.is_file() and "scans" in (result := real_results()):
        return result["scans"]
    root = real_root()
    if root is None:
        return None
    return {name: len(open_dataset(root, name)) for name in ("train", "val")}


def open_vs_closed_figure(m_c: RealNet, m_o: RealNet, scan: Scan):
    """Ground truth | M_c | MSP open-set | REAL open-set (Eq. 10) on one scan of the KITTI
    split, each open-set panel at the λ_th that flags half of the scan's novel points (Fig. 5's
    rule, :func:`~real_mini.experiments.comparison.comparison_figure`)."""
    from real_mini.experiments.comparison import comparison_figure  # heavy imports stay lazy

    return comparison_figure(m_c, m_o, scan, get_split("kitti"))


def real_model_card(path: str | Path):
    """The model card of a model trained on the real scans (see :func:`model_card`)."""
    from IPython.display import Markdown

    from real_mini.experiments.course.common import STAGE_NAMES

    path = Path(path)
    payload = read_checkpoint(path)
    cfg = payload["train_config"]
    sizes = real_split_sizes() or {}
    train, val = (f" {sizes[k]}" if k in sizes else "" for k in ("train", "val"))
    scores = ""
    if RESULTS.is_file():
        rows = real_results()["oseg"]["table1"]
        row = rows["closed" if payload["stage"] == "closed" else "real"]
        scores = f" On the{val} real val scans it scores mIoU_old {row['miou_old']:.1f}"
        scores += (f", unknown AUROC {row['auroc']:.1f}." if payload["stage"] == "open" else ".")
    start = " from the KITTI world's M_c" if cfg["init"] and payload["stage"] == "closed" else ""
    return Markdown(
        f"**`{path.name}`**: {STAGE_NAMES[payload['stage']]}, trained by `real-mini real` for "
        f"{cfg['epochs']} epochs on the{train} real SemanticKITTI train scans{start} "
        f"({payload['num_parameters']:,} parameters; licence CC BY-NC-SA, see "
        f"`semantickitti_mini_LICENCE.md`).{scores}")
