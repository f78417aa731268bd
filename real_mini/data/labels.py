"""Per-scan label files: the labels an annotator gave the discovered objects of a round.

A label file is an ``.npz`` with one int64 array of model ids per scan (the
scan name with ``/`` written ``__``). ``Incremental(novel_labels=path)`` trains
an incremental step on it instead of the ground truth of the new class.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np

from real_mini.data.formats import atomic_path
from real_mini.errors import FormatError


def save_labels(path: str | Path, labels: dict[str, np.ndarray]) -> Path:
    """Write per-scan labels (model ids), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{k.replace("/", "__"): v for k, v in labels.items()})
    return path


def load_labels(path: str | Path) -> dict[str, np.ndarray]:
    """The labels of :func:`save_labels`, by scan name; a one-line error for any other file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k.replace("__", "/"): z[k].astype(np.int64) for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise FormatError(f"{path}: not a real-mini label file ({e})") from e


def labels_fingerprint(labels: dict[str, np.ndarray]) -> str:
    """A digest of per-scan labels (as :func:`load_labels` returns them): of the labels, not
    of their file, whose zip entries carry the time they were written and follow the order
    they were given."""
    h = hashlib.sha256()
    for name, lab in sorted(labels.items()):
        lab = np.ascontiguousarray(lab, dtype=np.int64)
        h.update(name.encode())
        h.update(lab.tobytes())
    return h.hexdigest()
