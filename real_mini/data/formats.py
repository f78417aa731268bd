"""Readers and writers of the real data sets' on-disk formats.

SemanticKITTI (Behley et al., ICCV 2019)::

    ROOT/sequences/SS/velodyne/NNNNNN.bin    float32 (x, y, z, remission) per point
    ROOT/sequences/SS/labels/NNNNNN.label    uint32: semantic id (lower 16 bits),
                                             instance id (upper 16 bits)

nuScenes lidarseg / panoptic (Fong et al., 2021)::

    ROOT/samples/LIDAR_TOP/<token>.pcd.bin             float32 (x, y, z, intensity, ring)
    ROOT/lidarseg/<version>/<token>_lidarseg.bin       uint8 general-class id per point
    ROOT/panoptic/<version>/<token>_panoptic.npz       uint16 'data' = class*1000 + instance

Our own worlds add a small index (``realmini_index.json``) listing the scans of
each split, so no devkit is needed. Instance ids are kept at full width in
memory (the reference code truncated them to 8 bits, merging objects).

Every problem with a file raises :class:`FormatError` naming the file and the
fix; every write is atomic (temp file + rename), so an interrupted run never
leaves a half-written file behind.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from real_mini.data.scan import Scan
from real_mini.data.taxonomy import NUSCENES, SEMANTIC_KITTI, Taxonomy
from real_mini.errors import FormatError

INDEX_NAME = "realmini_index.json"
NUSCENES_VERSION = "v1.0-realmini"


# ---------------------------------------------------------------- atomic I/O
def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path beside ``path``; on success it is flushed to disk and renamed
    over ``path`` in one ``os.replace``, so no reader ever sees a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600 files; use the usual permissions
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json_atomic(path: str | os.PathLike, obj: object) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


# ----------------------------------------------------------------- checks
def _read_raw(path: Path, itemsize: int, what: str) -> bytes:
    if not path.is_file():
        raise FormatError(f"{path}: {what} file not found")
    data = path.read_bytes()
    if len(data) % itemsize:
        raise FormatError(
            f"{path}: size {len(data)} bytes is not a multiple of {itemsize} "
            f"(one {what} record); the file is truncated or not a {what} file"
        )
    return data


def check_points(points: np.ndarray, path: Path | str) -> np.ndarray:
    if points.shape[0] == 0:
        raise FormatError(f"{path}: the scan is empty (0 points)")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise FormatError(
            f"{path}: {int(bad.sum())} points have NaN or infinite values "
            f"(first at point {first}); clean the scan before use"
        )
    return points


def check_semantic(semantic: np.ndarray, taxonomy: Taxonomy, path: Path | str) -> None:
    known = np.zeros(max(max(taxonomy.learning_map) + 1, int(semantic.max(initial=0)) + 1), bool)
    known[list(taxonomy.learning_map)] = True
    bad = ~known[semantic]
    if bad.any():
        ids = np.unique(semantic[bad])[:8].tolist()
        raise FormatError(
            f"{path}: label ids {ids} are not in the {taxonomy.name} label map; "
            f"is this file from another data set?"
        )


def _check_count(n_labels: int, n_points: int, path: Path) -> None:
    if n_labels != n_points:
        raise FormatError(
            f"{path}: {n_labels} labels for a scan of {n_points} points; "
            "label and scan files do not belong together"
        )


# ----------------------------------------------------------- SemanticKITTI
def read_kitti_points(path: str | os.PathLike) -> np.ndarray:
    """(N, 4) float32 points of a SemanticKITTI ``.bin``."""
    path = Path(path)
    raw = _read_raw(path, 16, "velodyne .bin (4 x float32)")
    return check_points(np.frombuffer(raw, dtype=np.float32).reshape(-1, 4).copy(), path)


def read_kitti_labels(
    path: str | os.PathLike, num_points: int | None = None, taxonomy: Taxonomy = SEMANTIC_KITTI
) -> tuple[np.ndarray, np.ndarray]:
    """(semantic raw ids uint32, instance ids uint32) of a ``.label`` file."""
    path = Path(path)
    label = np.frombuffer(_read_raw(path, 4, ".label (uint32)"), dtype=np.uint32)
    if num_points is not None:
        _check_count(label.size, num_points, path)
    semantic = label & 0xFFFF
    check_semantic(semantic, taxonomy, path)
    return semantic.astype(np.uint32), (label >> 16).astype(np.uint32)


def kitti_label_path(bin_path: Path) -> Path:
    return bin_path.parent.parent / "labels" / (bin_path.stem + ".label")


def read_semantickitti(bin_path: str | os.PathLike, labels: bool | str = "auto") -> Scan:
    """Read one scan; ``labels='auto'`` uses the ``.label`` beside it when present."""
    bin_path = Path(bin_path)
    points = read_kitti_points(bin_path)
    label_path = kitti_label_path(bin_path)
    semantic = instance = None
    if labels is True or (labels == "auto" and label_path.is_file()):
        semantic, instance = read_kitti_labels(label_path, len(points))
    name = f"{bin_path.parent.parent.name}/{bin_path.stem}"
    return Scan(points, semantic, instance, name=name)


def write_semantickitti(root: str | os.PathLike, sequence: str, frame: int, scan: Scan) -> Path:
    """Write ``scan`` into ``root/sequences/<sequence>/`` atomically; return the .bin path."""
    seq = Path(root) / "sequences" / sequence
    bin_path = seq / "velodyne" / f"{frame:06d}.bin"
    label = None
    if scan.semantic is not None:  # validate before writing anything
        instance = scan.instance if scan.instance is not None else np.zeros(len(scan), np.uint32)
        if int(np.max(instance, initial=0)) > 0xFFFF or int(np.max(scan.semantic)) > 0xFFFF:
            raise FormatError(f"{bin_path}: ids do not fit the 16+16-bit SemanticKITTI label")
        label = (instance.astype(np.uint32) << 16) | scan.semantic.astype(np.uint32)
    write_bytes_atomic(bin_path, np.ascontiguousarray(scan.points, dtype=np.float32).tobytes())
    if label is not None:
        write_bytes_atomic(kitti_label_path(bin_path), label.tobytes())
    return bin_path


def list_semantickitti(root: str | os.PathLike, sequences: list[str]) -> list[Path]:
    """The ``.bin`` files of the given sequences, sorted."""
    root = Path(root)
    if not (root / "sequences").is_dir():
        raise FormatError(f"{root}: no 'sequences' folder; pass the SemanticKITTI dataset root")
    out: list[Path] = []
    for s in sequences:
        folder = root / "sequences" / s / "velodyne"
        if not folder.is_dir():
            raise FormatError(f"{folder}: sequence {s} is missing")
        out += sorted(folder.glob("*.bin"))
    return out


# ---------------------------------------------------------------- nuScenes
def read_nuscenes_points(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) float32 points (intensity scaled to [0, 1]) and (N,) ring of a ``.pcd.bin``."""
    path = Path(path)
    raw = _read_raw(path, 20, "nuScenes .pcd.bin (5 x float32)")
    arr = np.frombuffer(raw, dtype=np.float32).reshape(-1, 5)
    check_points(arr, path)
    ring = arr[:, 4]
    if ((ring < 0) | (ring > np.iinfo(np.int16).max)).any():
        raise FormatError(
            f"{path}: ring index (5th value) outside 0..32767; the file is not a nuScenes "
            ".pcd.bin (x, y, z, intensity, ring) or is corrupted"
        )
    points = arr[:, :4].copy()
    points[:, 3] /= 255.0
    return points, ring.astype(np.int16)


def read_nuscenes_lidarseg(path: str | os.PathLike, num_points: int) -> np.ndarray:
    path = Path(path)
    sem = np.frombuffer(_read_raw(path, 1, "lidarseg .bin (uint8)"), dtype=np.uint8)
    _check_count(sem.size, num_points, path)
    sem = sem.astype(np.uint32)
    check_semantic(sem, NUSCENES, path)
    return sem


def read_nuscenes_panoptic(path: str | os.PathLike, num_points: int) -> tuple[np.ndarray, ...]:
    """(semantic, instance) from a panoptic ``.npz`` (``data`` = class * 1000 + instance)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: panoptic label file not found")
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an .npz archive")
        with z:
            data = z["data"]
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise FormatError(f"{path}: not a nuScenes panoptic .npz with a 'data' array ({e})") from e
    if data.ndim != 1 or not (np.issubdtype(data.dtype, np.integer) or data.dtype == bool):
        raise FormatError(
            f"{path}: 'data' is a {data.dtype} array of shape {data.shape}; a nuScenes panoptic "
            "label is one unsigned integer (class * 1000 + instance) per point"
        )
    if data.size and (int(data.min()) < 0 or int(data.max()) > 0xFFFFFFFF):
        raise FormatError(f"{path}: panoptic labels outside 0..2**32-1; not a panoptic label file")
    _check_count(data.size, num_points, path)
    data = data.astype(np.uint32)
    sem = data // 1000
    check_semantic(sem, NUSCENES, path)
    return sem, data % 1000


def write_nuscenes(root: str | os.PathLike, token: str, scan: Scan) -> dict[str, str]:
    """Write a scan in the lidarseg + panoptic layout; return its index entry."""
    root = Path(root)
    ring = scan.ring if scan.ring is not None else np.zeros(len(scan), np.int16)
    arr = np.concatenate(
        [scan.points[:, :3], scan.points[:, 3:4] * 255.0, ring[:, None]], axis=1
    ).astype(np.float32)
    entry = {"lidar": f"samples/LIDAR_TOP/{token}.pcd.bin"}
    write_bytes_atomic(root / entry["lidar"], arr.tobytes())
    if scan.semantic is not None:
        if int(scan.semantic.max()) > 255:
            raise FormatError(f"{token}: nuScenes semantic ids must fit in uint8")
        entry["lidarseg"] = f"lidarseg/{NUSCENES_VERSION}/{token}_lidarseg.bin"
        write_bytes_atomic(root / entry["lidarseg"], scan.semantic.astype(np.uint8).tobytes())
        instance = scan.instance if scan.instance is not None else np.zeros(len(scan), np.uint32)
        if int(np.max(instance, initial=0)) >= 1000:
            raise FormatError(f"{token}: nuScenes panoptic instance ids must be < 1000")
        entry["panoptic"] = f"panoptic/{NUSCENES_VERSION}/{token}_panoptic.npz"
        data = (scan.semantic.astype(np.uint32) * 1000 + instance).astype(np.uint16)
        with atomic_path(root / entry["panoptic"]) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, data=data)
    return entry


def read_nuscenes(root: str | os.PathLike, entry: dict[str, str], name: str = "") -> Scan:
    """Read the scan an index entry points at (labels when the entry has them)."""
    root = Path(root)
    points, ring = read_nuscenes_points(root / entry["lidar"])
    semantic = instance = None
    if "panoptic" in entry:
        semantic, instance = read_nuscenes_panoptic(root / entry["panoptic"], len(points))
    elif "lidarseg" in entry:
        semantic = read_nuscenes_lidarseg(root / entry["lidarseg"], len(points))
    return Scan(points, semantic, instance, ring, name=name)


def read_nuscenes_devkit_index(root: str | os.PathLike, version: str) -> dict:
    """Build an index from the official devkit tables (``<version>/lidarseg.json``, ...).

    Splits come from the scene names of ``nuscenes.utils.splits`` when the
    devkit is installed; otherwise every labelled scan lands in ``all``.
    """
    root = Path(root)
    tables = root / version
    try:
        lidarseg = json.loads((tables / "lidarseg.json").read_text())
        sample_data = {r["token"]: r for r in json.loads((tables / "sample_data.json").read_text())}
        samples = {r["token"]: r for r in json.loads((tables / "sample.json").read_text())}
        scenes = {r["token"]: r["name"] for r in json.loads((tables / "scene.json").read_text())}
    except (OSError, json.JSONDecodeError, KeyError) as e:
        raise FormatError(f"{tables}: cannot read the nuScenes devkit tables ({e})") from e
    try:
        from nuscenes.utils.splits import create_splits_scenes  # type: ignore

        scene_split = {s: k for k, names in create_splits_scenes().items() for s in names}
    except ImportError:
        scene_split = {}
    index: dict = {"format": "nuscenes", "version": version, "splits": {}, "scans": {}}
    for rec in lidarseg:
        sd = sample_data[rec["sample_data_token"]]
        scene = scenes[samples[sd["sample_token"]]["scene_token"]]
        split = scene_split.get(scene, "all")
        token = rec["sample_data_token"]
        index["scans"][token] = {"lidar": sd["filename"], "lidarseg": rec["filename"]}
        index["splits"].setdefault(split, []).append(token)
    return index
