"""What every notebook shares: the work folder, shipped checkpoints, tiny worlds, live runs.

A notebook gets a model in one of two explicit ways, and says which:

* :func:`shipped` loads a checkpoint that ``real-mini reproduce --full`` trained and
  ``real-mini ship`` copied into ``data_samples/checkpoints`` (M_c, M_o, the upper
  bound and the REAL incremental models of both worlds);
* :func:`train_live` trains one run here, in about a minute, with exactly the
  config the cell passes (a finished run of the same config is reused).

:func:`course_model` picks between them for the notebooks' ``RETRAIN`` switch, and
:func:`model_card` says in one paragraph what a checkpoint is and how it was trained.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import get_split
from real_mini.model.network import RealNet, load_checkpoint, read_checkpoint
from real_mini.training.trainer import TrainConfig

REPO = Path(__file__).resolve().parents[3]
#: the checkpoints ``real-mini ship`` writes (``<world>_<name>.pt`` and ``<world>_metrics.json``);
#: ``$REAL_MINI_CHECKPOINTS`` points the course at another folder.
CHECKPOINTS = Path(os.environ.get("REAL_MINI_CHECKPOINTS") or REPO / "data_samples" / "checkpoints")
#: scratch folder of the notebooks (worlds, live runs); safe to delete. ``_work`` under the
#: directory the kernel starts in (a notebook's own folder in Jupyter and under nbval), or
#: ``$REAL_MINI_WORK``: never inside the installed package.
WORK = Path(os.environ.get("REAL_MINI_WORK") or Path.cwd() / "_work").resolve()
TINY_SIZES = {"train": 8, "val": 2, "test": 4}
#: the tiny world where notebooks 3 and 5 rank methods: on 4 test scans one object decides
#: AUPR and the IL ranking, 12 hold enough novel objects for the ranking to be the method's
RANKING_SIZES = {**TINY_SIZES, "test": 12}
RENDER_SIZE = {"width": 960, "height": 600}
#: what ``course_model(..., retrain=True)`` trains live on the tiny world's 8 train scans:
#: M_c with the default backbone (240 steps, about 35 s on 2 cores), then M_o from it (r =
#: the world's ``num_redundant_for``, so every novel class can be promoted in turn), and
#: the schedule of notebook 5's live IL runs. A 37 k-parameter backbone trained 8 epochs
#: instead reached test mIoU_old 16 on notebook 5's 12 test scans, too weak for its lesson
#: (docs/decisions.md, "live models").
LIVE_RECIPES = {
    "closed": {"epochs": 30, "batch_size": 1},
    # picked on 12 val scans of the tiny world's seed: the highest AUROC whose mIoU_old stays
    # within 3 points of M_c's (the quick protocol's rule; docs/decisions.md, "live models")
    "open": {"epochs": 8, "batch_size": 1, "lr": 1e-4},
    # notebook 5's IL step from the shipped M_o, at the quick protocol's rates: 6 epochs of the
    # 8 tiny train scans; at 3, REAL's val mIoU trailed Feature extraction's on both seeds
    # probed (docs/decisions.md, "IL schedule")
    "incremental": {"epochs": 6, "batch_size": 1, "seed": 0},
}
STAGE_NAMES = {"closed": "M_c, the closed-set model (Eq. 1)",
               "open": "M_o, the open-set model (Eq. 8)",
               "upper": "the upper bound (all classes labelled, trained from scratch)",
               "incremental": "M_i, an incremental model (Eq. 11)"}


def tiny_world(out: str | Path | None = None, sizes: dict[str, int] | None = None,
               seed: int = 0, world: str = "kitti") -> Path:
    """Generate (or reuse) a small KITTI-like (or nuScenes-like) world for live training.

    Its scans are the first ones of the full world of the same seed (scan seeds do
    not depend on the split sizes), so the shipped models never saw its test scans.
    """
    default = WORK / ("world" if world == "kitti" else f"world_{world}")
    out = Path(out) if out is not None else default
    return generate_world(world, out, sizes or TINY_SIZES, seed=seed, progress=False)


def ranking_world(world: str = "kitti") -> Path:
    """The tiny world with :data:`RANKING_SIZES` (same train and val scans as :func:`tiny_world`,
    more test scans), shared by notebooks 3 and 5."""
    return tiny_world(WORK / f"world_{world}_ranking", RANKING_SIZES, world=world)


def shipped(world: str, name: str) -> tuple[RealNet, Path]:
    """The shipped checkpoint ``<world>_<name>.pt``: ``closed``, ``open``, ``upper``, ``il``
    (KITTI world, 18 + 1) or ``il_step1`` ... ``il_step4`` (nuScenes world, one class per step)."""
    path = CHECKPOINTS / f"{world}_{name}.pt"
    if not path.is_file():
        have = sorted(p.stem for p in CHECKPOINTS.glob("*.pt"))
        raise FileNotFoundError(
            f"{path}: no such shipped checkpoint (shipped: {', '.join(have) or 'none'}); make "
            "them with `real-mini reproduce --full --out runs/full` and `real-mini ship "
            "--results runs/full`, or set RETRAIN = True to train tiny models live")
    return load_checkpoint(path, split=get_split(world))[0], path


def ship_record(folder: Path, world: str) -> dict:
    """The ``<world>_metrics.json`` that ``real-mini ship`` wrote into ``folder`` (no models
    when there is none)."""
    path = folder / f"{world}_metrics.json"
    return json.loads(path.read_text()) if path.is_file() else {"models": {}}


def shipped_training(world: str, name: str) -> dict:
    """How ``real-mini reproduce`` trained the shipped ``<world>_<name>.pt`` (its ship
    record's epochs, training scans, backbone), for prose that quotes the run behind a model."""
    return ship_record(CHECKPOINTS, world)["models"][f"{world}_{name}.pt"]["trained"]


def committed_results(kind: str, world: str, mode: str = "full") -> dict:
    """A committed ``reproduce`` result (``docs/results/<mode>/<kind>_<world>.json``), so the
    notebooks quote the same numbers as the README; ``kind``: oseg, il or open_world."""
    path = REPO / "docs" / "results" / mode / f"{kind}_{world}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not committed; `real-mini reproduce --{mode}` writes it")
    return json.loads(path.read_text())


def train_live(stage: str, world: str, root: str | Path, name: str,
               init: str | Path | None = None, work: str | Path | None = None,
               **train_kw) -> tuple[RealNet, Path]:
    """Train ``stage`` on ``root`` into ``<work>/<name>`` with exactly ``train_kw``.

    A finished run of the same config in that folder is reused; a run of another
    config there is replaced (it is the notebooks' scratch folder).
    """
    from real_mini.experiments.oseg import train_or_reuse  # heavy imports stay lazy

    out = Path(work) if work is not None else WORK / "runs"
    cfg = TrainConfig.from_dict(dict(stage=stage, data=str(root), out=str(out / name),
                                     world=world, init=None if init is None else str(init),
                                     **train_kw))
    path = train_or_reuse(cfg, force=True)
    return load_checkpoint(path, split=get_split(world), stage=stage)[0], path


def course_model(stage: str, world: str, root: str | Path, retrain: bool = False,
                 init: str | Path | None = None, work: str | Path | None = None,
                 ) -> tuple[RealNet, Path]:
    """M_c (``closed``) or M_o (``open``) for a notebook: the shipped model, or with
    ``retrain`` a tiny live one (:data:`LIVE_RECIPES`; M_o from the ``init`` M_c)."""
    from real_mini.experiments.oseg import num_redundant_for

    if not retrain:
        return shipped(world, stage)
    kw = dict(LIVE_RECIPES[stage])
    if stage == "open":
        kw["num_redundant"] = num_redundant_for(get_split(world))
    return train_live(stage, world, root, f"{world}-{stage}", init=init, work=work, **kw)


def model_card(path: str | Path):
    """One Markdown paragraph: which model ``path`` is, and how and on how much it was trained."""
    from IPython.display import Markdown

    from real_mini.experiments.course.real import REAL_MODELS, real_model_card
    from real_mini.experiments.ship import training_record

    path = Path(path)
    if path.name in REAL_MODELS.values():
        return real_model_card(path)
    payload = read_checkpoint(path)
    cfg, model_cfg = payload["train_config"], payload["model_config"]
    what = STAGE_NAMES[payload["stage"]]
    if cfg["stage"] == "incremental":
        what += f", method `{cfg['method']}`, {cfg['step']} novel class(es) known"
    shipped_as = ship_record(path.parent, cfg["world"])
    record = shipped_as["models"].get(path.name)
    params = f"{payload['num_parameters']:,} parameters"
    if record is not None:
        trained = record["trained"]
        novel = (f", mIoU_novel {record['miou_novel']:.1f}" if record["knows_novel"] else "")
        return Markdown(
            f"**`{path.name}`**: {what}. Shipped with the repository: a "
            f"`{trained['backbone']}` backbone, {params}, trained by `real-mini reproduce` "
            f"for {trained['epochs']} epochs on {_scans(trained['train_scans'])} of the "
            f"{cfg['world']} world. On the first {shipped_as['test_scans']} test scans it scores "
            f"mIoU_old {record['miou_old']:.1f}{novel}.")
    trained = training_record(path)
    return Markdown(
        f"**Trained live** in `{path.parent}`: {what}. A `{trained['backbone']}` backbone "
        f"with widths {list(model_cfg['widths'])}, {params}, {trained['epochs']} epochs on "
        f"{_scans(trained['train_scans'])} of the {cfg['world']} world.")


def _scans(n: int | None) -> str:
    return "? training scans" if n is None else f"{n} training scan{'' if n == 1 else 's'}"


def check_lesson(claims: dict[str, bool]) -> None:
    """Print each claim of a notebook's lesson with whether it holds on the data shown, then
    fail if one does not. The notebooks mark these cells ``# NBVAL_CHECK_OUTPUT``: nbval
    compares the printed lines, so a claim that stops holding, or is dropped, fails the test."""
    for claim, holds in claims.items():
        print(f"{'holds' if holds else 'FAILS'}: {claim}")
    failed = [claim for claim, holds in claims.items() if not holds]
    if failed:
        raise AssertionError("the lesson does not hold on this data: " + "; ".join(failed))
