"""Data sets on disk (synthetic worlds or real data) and the open-world label views.

A data set root is either one of our worlds (it carries ``realmini_index.json``
naming its format and splits) or a real SemanticKITTI / nuScenes folder. Both
are read through the same readers of :mod:`real_mini.data.formats`.

Which labels a stage may see (paper Sec. 5.1) is decided in one place,
:func:`stage_lut`:

* ``closed`` / ``open`` (training M_c, M_o): old classes only, novel void;
* ``incremental`` step k: only the k-th novel class is labelled, all else void;
* ``upper``: every class (the upper bound of Tab. 1 / Tab. 3);
* ``eval`` after k incremental steps: old and the first k novel classes keep
  their ids, the remaining novel classes become *unknown* (model id 0).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from real_mini.data import formats
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split, Taxonomy, get_taxonomy
from real_mini.errors import ConfigError, FormatError

#: SemanticKITTI's official sequences (the test sequences 11-21 carry no labels,
#: so like the paper we report on the validation sequence).
KITTI_SPLITS = {
    "train": ["00", "01", "02", "03", "04", "05", "06", "07", "09", "10"],
    "val": ["08"],
    "test": ["08"],
}
STAGES = ("closed", "open", "incremental", "upper", "eval")


def stage_lut(split: Split, stage: str, step: int = 0, known: int | None = None) -> np.ndarray:
    """Training id -> model id for a stage (see the module docstring).

    For ``incremental``, ``step`` is the number of novel classes known AFTER the
    step and ``known`` the number known before it (default ``step - 1``: one
    class per step); the classes ``novel[known:step]`` are labelled.
    """
    if stage in ("closed", "open"):
        return split.to_model_lut(known_novel=0, novel_as="ignore")
    if stage == "upper":
        return split.to_model_lut(known_novel=len(split.novel), novel_as="ignore")
    if stage == "incremental":
        if not 1 <= step <= len(split.novel):
            raise ConfigError(f"incremental step must be in 1..{len(split.novel)}, got {step}")
        known = step - 1 if known is None else known
        if not 0 <= known < step:
            raise ConfigError(f"an incremental step must add classes: known={known}, step={step}")
        full = split.to_model_lut(known_novel=step, novel_as="ignore")
        new = full > split.num_old + known
        return np.where(new, full, IGNORE)
    if stage == "eval":
        return split.to_model_lut(known_novel=step, novel_as="unknown")
    raise ConfigError(f"unknown stage {stage!r}; use one of {', '.join(STAGES)}")


def model_labels(
    scan: Scan, split: Split, stage: str, step: int = 0, known: int | None = None
) -> np.ndarray:
    """(N,) int64 model-space labels of ``scan`` for ``stage``; unlabelled -> IGNORE."""
    if scan.semantic is None:
        return np.full(len(scan), IGNORE, dtype=np.int64)
    train = split.taxonomy.lut()[scan.semantic]
    train = np.where(train < 0, 0, train)
    return stage_lut(split, stage, step, known)[train]


def most_novel_scan(data: LidarDataset, split: Split) -> int:
    """Index of the scan with the most novel (eval-unknown) points (the nearest, largest
    object: Fig. 5 shows :func:`~real_mini.experiments.comparison.typical_scan` instead)."""
    counts = [int((model_labels(data[i], split, "eval") == UNKNOWN).sum())
              for i in range(len(data))]
    return int(np.argmax(counts))


def novel_objects(scan: Scan, split: Split) -> dict[str, list[np.ndarray]]:
    """The point indices of each novel object of ``scan`` (one array per instance id), by
    novel class name: what a figure's callouts box."""
    gt = model_labels(scan, split, "eval", step=len(split.novel))
    objects = {}
    for k, name in enumerate(split.novel):
        m = gt == 1 + split.num_old + k
        objects[name] = [np.flatnonzero(m & (scan.instance == i))
                         for i in np.unique(scan.instance[m]) if i > 0]
    return objects


@dataclass
class LidarDataset:
    """The scans of one split of a data set root, read on demand (optionally cached)."""

    root: Path
    format: str
    entries: list[tuple[str, dict]]
    taxonomy: Taxonomy
    cache: bool = True

    def __post_init__(self) -> None:
        self._cache: dict[int, Scan] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i: int) -> Scan:
        if i in self._cache:
            return self._cache[i]
        name, entry = self.entries[i]
        if self.format == "semantickitti":
            scan = formats.read_semantickitti(self.root / entry["lidar"])
            scan.name = name
        else:
            scan = formats.read_nuscenes(self.root, entry, name=name)
        if self.cache:
            self._cache[i] = scan
        return scan

    def names(self) -> list[str]:
        return [n for n, _ in self.entries]

    def subset(self, names: list[str]) -> LidarDataset:
        """The scans ``names`` of this split, in that order."""
        entries = dict(self.entries)
        missing = [n for n in names if n not in entries]
        if missing:
            raise ConfigError(f"{self.root}: scans {missing[:3]} are not in this split "
                              f"(it holds {', '.join(self.names()[:3])}, ...)")
        if not names:
            raise ConfigError(f"{self.root}: an empty list of scans")
        return LidarDataset(self.root, self.format, [(n, entries[n]) for n in names],
                            self.taxonomy, self.cache)

    def fingerprint(self) -> str:
        """A digest of which scans this split holds and of their files' sizes.

        A run records the fingerprints of the splits it read, so that a reused
        checkpoint is known to come from the same data (``train_or_reuse``):
        a world regenerated with another seed or other split sizes changes them.
        Sizes, not contents: hashing a real data set (SemanticKITTI: 46 GB)
        would take longer than the check saves.
        """
        h = hashlib.sha256(self.format.encode())
        for name, entry in self.entries:
            files = [self.root / p for p in entry.values()]
            if self.format == "semantickitti":
                files.append(formats.kitti_label_path(self.root / entry["lidar"]))
            sizes = [f.stat().st_size if f.is_file() else -1 for f in files]
            h.update(json.dumps([name, sorted(entry.items()), sizes]).encode())
        return h.hexdigest()[:16]


def read_index(root: Path) -> dict | None:
    path = root / formats.INDEX_NAME
    if not path.is_file():
        return None
    try:
        index = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise FormatError(f"{path}: not valid JSON ({e}); regenerate the world") from e
    if not isinstance(index, dict):
        raise FormatError(f"{path}: not a real-mini index (a JSON object); regenerate the world")
    for key, kind in (("format", str), ("splits", dict), ("scans", dict)):
        if key not in index:
            raise FormatError(f"{path}: missing field {key!r}; regenerate the world")
        if not isinstance(index[key], kind):
            raise FormatError(f"{path}: field {key!r} must be a JSON {kind.__name__} "
                              f"({'string' if kind is str else 'object'}); regenerate the world")
    for split, names in index["splits"].items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise FormatError(f"{path}: splits.{split} must be a list of scan names; "
                              "regenerate the world")
        missing = [n for n in names if not isinstance(index["scans"].get(n), dict)
                   or not isinstance(index["scans"][n].get("lidar"), str)
                   or not all(isinstance(v, str) for v in index["scans"][n].values())]
        if missing:
            raise FormatError(f"{path}: split {split!r} names scans without a valid entry in "
                              f"'scans' (a 'lidar' path): {missing[:3]}; regenerate the world")
    return index


def parse_splits(specs: list[str]) -> dict[str, list[str]]:
    """SemanticKITTI sequences per split from ``NAME=SEQS`` items, SEQS a comma list of
    sequences and inclusive ranges: ``["train=00-07,09-10", "val=08"]``. A missing test
    split is the val split (the paper's protocol: val = test = 08)."""
    splits: dict[str, list[str]] = {}
    for spec in specs:
        name, eq, seqs = spec.partition("=")
        if not eq or name not in ("train", "val", "test") or not seqs:
            raise ConfigError(f"--splits {spec!r}: write NAME=SEQUENCES with NAME train, val or "
                              "test, e.g. train=00-07,09-10 val=08")
        if name in splits:
            raise ConfigError(f"--splits names {name!r} twice")
        out: list[str] = []
        for part in seqs.split(","):
            lo, dash, hi = part.partition("-")
            if not (lo.isdigit() and (not dash or hi.isdigit())) or (dash and int(hi) < int(lo)):
                raise ConfigError(f"--splits {spec!r}: {part!r} is not a sequence number or a "
                                  "range LOW-HIGH of them, e.g. 00-07")
            out += [f"{i:02d}" for i in range(int(lo), int(hi if dash else lo) + 1)]
        splits[name] = list(dict.fromkeys(out))
    for need in ("train", "val"):
        if need not in splits:
            raise ConfigError(f"--splits has no {need} split; e.g. train=00-07,09-10 val=08")
    splits.setdefault("test", splits["val"])
    return splits


def kitti_index(root: Path, splits: dict[str, list[str]] | None = None) -> dict:
    """The index of a SemanticKITTI root: the scans of each split's sequences (``splits``:
    sequences per split; None: the paper's, :data:`KITTI_SPLITS`, where present)."""
    strict = splits is not None
    present = sorted(p.parent.name for p in (root / "sequences").glob("*/velodyne"))
    if strict:
        missing = sorted({s for seqs in splits.values() for s in seqs} - set(present))
        if missing:
            raise FormatError(f"{root / 'sequences'}: no velodyne/ folder for sequences "
                              f"{', '.join(missing)}; this root holds "
                              f"{', '.join(present) or 'none'}")
    scans, names_of = {}, {}
    for name, seqs in (splits or KITTI_SPLITS).items():
        names = []
        for p in formats.list_semantickitti(root, [s for s in seqs if s in present]):
            key = f"{p.parent.parent.name}/{p.stem}"
            scans[key] = {"lidar": str(p.relative_to(root))}
            names.append(key)
        if strict and not names:
            raise FormatError(f"{root}: split {name!r} (sequences {', '.join(seqs)}) holds no "
                              "velodyne/*.bin scan")
        names_of[name] = names
    return {"format": "semantickitti", "splits": names_of, "scans": scans}


def write_kitti_index(root: str | Path, splits: dict[str, list[str]], force: bool = False
                      ) -> Path:
    """Write ``root``'s index (:data:`~real_mini.data.formats.INDEX_NAME`) with ``splits``;
    an existing index is replaced only with ``force``."""
    root = Path(root)
    if not (root / "sequences").is_dir():
        raise FormatError(f"{root}: no 'sequences' folder; pass the SemanticKITTI dataset root")
    path = root / formats.INDEX_NAME
    if path.exists() and not force:
        raise ConfigError(f"{path} exists (its splits decide); pass --force to replace it")
    formats.write_json_atomic(path, kitti_index(root, splits))
    return path


def detect_format(root: Path) -> str:
    if (root / "sequences").is_dir():
        return "semantickitti"
    if any(root.glob("v1.0-*/lidarseg.json")):
        return "nuscenes"
    raise FormatError(
        f"{root}: neither a SemanticKITTI root (no 'sequences/') nor a nuScenes root "
        f"(no 'v1.0-*/lidarseg.json'); generate a world with `real-mini generate` or pass --format"
    )


def open_dataset(
    root: str | Path, split_name: str, format: str | None = None, cache: bool = True
) -> LidarDataset:
    """Open one split (``train``, ``val``, ``test``) of a world or a real data set."""
    root = Path(root)
    if not root.is_dir():
        raise FormatError(f"{root}: data folder not found; generate it with `real-mini generate`")
    index = read_index(root)
    if index is None:
        fmt = format or detect_format(root)
        if fmt == "semantickitti":
            index = kitti_index(root)
        else:
            versions = sorted(p.parent.name for p in root.glob("v1.0-*/lidarseg.json"))
            if not versions:
                raise FormatError(f"{root}: no nuScenes devkit tables (v1.0-*/lidarseg.json)")
            index = formats.read_nuscenes_devkit_index(root, versions[-1])
    fmt = index["format"]
    if format is not None and format != fmt:
        raise FormatError(f"{root}: data are in {fmt} format, not {format}")
    if split_name not in index["splits"]:
        raise ConfigError(
            f"{root}: no split {split_name!r}; it has {', '.join(sorted(index['splits']))}"
        )
    names = index["splits"][split_name]
    if not names:
        raise FormatError(f"{root}: split {split_name!r} holds zero scans")
    entries = [(n, index["scans"][n]) for n in names]
    taxonomy = get_taxonomy(fmt)
    return LidarDataset(root, fmt, entries, taxonomy, cache=cache)
