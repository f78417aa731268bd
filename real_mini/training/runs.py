"""What a training run learned from, as one content digest: the run key.

A run's *inputs* are its effective config (every :class:`TrainConfig` field
except those marked ``runtime``: where and how fast it trains, not what it
learns), the digest of the bytes of its ``--init`` checkpoint, and the
fingerprints of the data it read (the train split always; the val split when
it fits a threshold or offsets there; the ``novel_labels`` file of an
open-world round). :func:`run_key` digests them. The trainer stores the inputs
in every checkpoint and beside ``model.pt`` (``run_inputs.json``).

Reusing a finished run and resuming a stopped one both mean "same key":
:func:`differences` recomputes each input the saved run names and lists, in
words, every one that changed. A run without saved inputs (written by an older
real-mini) has no key and is never reused.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from real_mini.data.dataset import open_dataset
from real_mini.data.labels import labels_fingerprint, load_labels
from real_mini.errors import CheckpointError, ConfigError, FormatError
from real_mini.model.network import read_checkpoint
from real_mini.training.config import TrainConfig

#: the file beside ``model.pt`` that holds a finished run's inputs
RUN_INPUTS = "run_inputs.json"
#: the key of the novel-labels digest among the data fingerprints
NOVEL_LABELS = "novel_labels"


def effective_config(cfg: TrainConfig) -> dict:
    """The config fields that decide what a run learns, JSON-normalised."""
    return json.loads(json.dumps(cfg.to_dict(runtime=False), default=str))


def file_digest(path: str | Path | None) -> str | None:
    """sha256 of a file's bytes (None for no file or one that cannot be read)."""
    if not path:
        return None
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def labels_digest(path: str | Path | None) -> str | None:
    """Digest of the labels in a ``novel_labels`` file (not of its bytes: a zip holds write
    times); None when there is none or it cannot be read."""
    if not path:
        return None
    try:
        return labels_fingerprint(load_labels(path))
    except FormatError:
        return None


def run_inputs(cfg: TrainConfig, data: dict[str, str | None]) -> dict:
    """Everything a run of ``cfg`` learns from; ``data`` are the fingerprints of what it read."""
    return {"config": effective_config(cfg), "init": file_digest(cfg.init), "data": dict(data)}


def run_key(inputs: dict) -> str:
    """The run key: a digest of :func:`run_inputs`."""
    blob = json.dumps(inputs, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _data_now(cfg: TrainConfig, name: str) -> str | None:
    if name == NOVEL_LABELS:
        return labels_digest(cfg.il.novel_labels)
    try:
        data = open_dataset(cfg.data, name)
        if name == "train" and cfg.scans is not None:  # the run read these scans only
            data = data.subset(cfg.scans)
        return data.fingerprint()
    except (ConfigError, FormatError):
        return None  # gone, or never there (the saved fingerprint is None then too)


def _renamed_fields(old: dict) -> dict:
    """A config saved before ``rc_lr_scale`` named it ``head_lr_scale`` and raised g_nm's rate
    with the RCs'; at 1.0 (every run but the quick protocol's REAL IL steps) both train the
    same, so such a run is still the same run. At another scale it is not, and says why."""
    if "head_lr_scale" not in old or "rc_lr_scale" in old:
        return old
    old = dict(old)
    scale = old.pop("head_lr_scale")
    old["rc_lr_scale"] = 1.0 if scale == 1.0 else f"{scale} for the whole head (head_lr_scale)"
    return old


def differences(saved: dict | None, cfg: TrainConfig) -> list[str]:
    """Every input of a saved run (``saved``: its :func:`run_inputs`) that ``cfg`` changes,
    in words; empty when both have the same key."""
    if not saved:
        return ["it has no run key (written by an older real-mini)"]
    now = effective_config(cfg)
    old = _renamed_fields(saved.get("config", {}))
    diff = [f"{k}: {old.get(k)!r} -> {now.get(k)!r}" for k in sorted(set(old) | set(now))
            if old.get(k) != now.get(k)]
    if saved.get("init") != file_digest(cfg.init):
        diff.append(f"the --init checkpoint {cfg.init} changed")
    data = dict(saved.get("data", {}))
    if cfg.il.novel_labels:
        data.setdefault(NOVEL_LABELS, "none")
    for name, digest in sorted(data.items()):
        if _data_now(cfg, name) != digest:
            diff.append(f"the novel labels of {cfg.il.novel_labels} changed" if name == NOVEL_LABELS
                        else f"the {name} split of {cfg.data} changed")
    return diff


def saved_inputs(run: str | Path) -> dict | None:
    """The inputs a finished run in folder ``run`` saved (None when it has none): its
    ``run_inputs.json``, or those in its ``model.pt`` when the run was stopped between
    the two writes."""
    try:
        value = json.loads((Path(run) / RUN_INPUTS).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        try:
            value = read_checkpoint(Path(run) / "model.pt").get("run_inputs")
        except CheckpointError:
            return None
    return value if isinstance(value, dict) else None
