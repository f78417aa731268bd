"""What every notebook shares: the work folder, shipped checkpoints, tiny worlds and models."""

from __future__ import annotations

import os
from pathlib import Path

from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import Split
from real_mini.model.network import RealNet, load_checkpoint
from real_mini.training.trainer import TrainConfig

REPO = Path(__file__).resolve().parents[3]
#: where the lead ships pre-trained course checkpoints (``kitti_closed.pt``, ``kitti_open.pt``).
CHECKPOINTS = REPO / "data_samples" / "checkpoints"
#: scratch folder of the notebooks (worlds, live runs); safe to delete. ``_work`` under the
#: directory the kernel starts in (a notebook's own folder in Jupyter and under nbval), or
#: ``$REAL_MINI_WORK``: never inside the installed package.
WORK = Path(os.environ.get("REAL_MINI_WORK") or Path.cwd() / "_work").resolve()
#: a backbone small enough to train in about a minute on 2 cores.
TINY_MODEL = {"widths": [8, 16, 32], "feat_dim": 32}
TINY_SIZES = {"train": 8, "val": 2, "test": 4}
RENDER_SIZE = {"width": 960, "height": 600}


def tiny_world(out: str | Path | None = None, sizes: dict[str, int] | None = None,
               seed: int = 0, world: str = "kitti") -> Path:
    """Generate (or reuse) a small KITTI-like (or nuScenes-like) world for live training."""
    default = WORK / ("world" if world == "kitti" else f"world_{world}")
    out = Path(out) if out is not None else default
    return generate_world(world, out, sizes or TINY_SIZES, seed=seed, progress=False)


def load_or_train(
    stage: str, root: Path, retrain: bool = False, init: str | Path | None = None,
    work: str | Path | None = None, split: Split | None = None, **train_kw,
) -> tuple[RealNet, Path]:
    """A shipped checkpoint (``data_samples/checkpoints/kitti_<stage>.pt``) or a live run.

    ``retrain=False`` loads the shipped checkpoint when it exists (only M_c and M_o of
    the KITTI world are shipped); otherwise (or
    with ``retrain=True``) the stage is trained into ``<work>/<run name>``, or
    reused when a finished run of the same config is already there (a run of
    another config in that scratch folder is deleted and retrained).
    """
    from real_mini.experiments.oseg import train_or_reuse  # heavy imports stay lazy

    shipped = CHECKPOINTS / f"kitti_{stage}.pt"
    course_stage = stage in ("closed", "open") and train_kw.get("world", "kitti") == "kitti"
    if not retrain and course_stage and shipped.is_file():
        print(f"loading the shipped checkpoint {shipped.relative_to(REPO)}")
        return load_checkpoint(shipped, split=split, stage=stage)[0], shipped
    name = train_kw.pop("name", stage)
    out = Path(work) if work is not None else WORK / "runs"
    cfg = TrainConfig(stage=stage, data=str(root), out=str(out / name), init=None if init is None
                      else str(init), model=dict(TINY_MODEL) if stage != "open" else {},
                      **train_kw)
    # the scratch folder: a run made with another config (or an older trainer) is replaced
    path = train_or_reuse(cfg, force=True)
    return load_checkpoint(path, split=split, stage=stage)[0], path
