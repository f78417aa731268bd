import json

import numpy as np
import pytest

from real_mini.data import formats
from real_mini.data.dataset import open_dataset
from real_mini.data.scan import Scan
from real_mini.errors import FormatError


def _scan(n=100, seed=0):
    r = np.random.default_rng(seed)
    pts = r.normal(size=(n, 4)).astype(np.float32)
    pts[:, 3] = r.random(n)
    sem = r.choice([10, 40, 50, 70, 20], n).astype(np.uint32)
    inst = np.where(np.isin(sem, [10, 20]), r.integers(1, 65536, n), 0).astype(np.uint32)
    return Scan(pts, sem, inst, r.integers(0, 64, n).astype(np.int16))


def test_semantickitti_round_trip_keeps_full_width_instances(tmp_path):
    scan = _scan()
    path = formats.write_semantickitti(tmp_path, "00", 7, scan)
    assert path.name == "000007.bin"
    back = formats.read_semantickitti(path)
    np.testing.assert_array_equal(back.points, scan.points)
    np.testing.assert_array_equal(back.semantic, scan.semantic)
    np.testing.assert_array_equal(back.instance, scan.instance)
    assert back.instance.max() > 255  # no 8-bit truncation
    assert not list(tmp_path.rglob("*.tmp"))


def test_nuscenes_round_trip(tmp_path):
    scan = _scan()
    scan.semantic = np.random.default_rng(1).choice([17, 24, 9], len(scan)).astype(np.uint32)
    scan.instance = np.where(scan.semantic == 17, 5, 0).astype(np.uint32)
    entry = formats.write_nuscenes(tmp_path, "tok", scan)
    back = formats.read_nuscenes(tmp_path, entry)
    np.testing.assert_allclose(back.points, scan.points, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(back.semantic, scan.semantic)
    np.testing.assert_array_equal(back.instance, scan.instance)
    np.testing.assert_array_equal(back.ring, scan.ring)


@pytest.mark.parametrize(
    "payload, match",
    [
        (b"\x00" * 17, "not a multiple of 16"),
        (b"", "empty"),
        (np.array([[np.nan, 0, 0, 0]], np.float32).tobytes(), "NaN or infinite"),
        (np.array([[np.inf, 0, 0, 0]], np.float32).tobytes(), "NaN or infinite"),
    ],
)
def test_bad_bin_files(tmp_path, payload, match):
    p = tmp_path / "x.bin"
    p.write_bytes(payload)
    with pytest.raises(FormatError, match=match) as e:
        formats.read_kitti_points(p)
    assert str(p) in str(e.value)


def test_bad_label_files(tmp_path):
    scan = _scan(10)
    path = formats.write_semantickitti(tmp_path, "00", 0, scan)
    label = formats.kitti_label_path(path)
    label.write_bytes(np.zeros(9, np.uint32).tobytes())
    with pytest.raises(FormatError, match="9 labels for a scan of 10 points"):
        formats.read_semantickitti(path)
    label.write_bytes(np.full(10, 1234, np.uint32).tobytes())
    with pytest.raises(FormatError, match=r"label ids \[1234\]"):
        formats.read_semantickitti(path)
    label.write_bytes(b"\x00" * 7)
    with pytest.raises(FormatError, match="multiple of 4"):
        formats.read_semantickitti(path)


def test_missing_things(tmp_path):
    with pytest.raises(FormatError, match="not found"):
        formats.read_kitti_points(tmp_path / "nope.bin")
    with pytest.raises(FormatError, match="data folder not found"):
        open_dataset(tmp_path / "missing", "train")
    with pytest.raises(FormatError, match="neither a SemanticKITTI"):
        open_dataset(tmp_path, "train")


def test_corrupt_index(tmp_path):
    (tmp_path / formats.INDEX_NAME).write_text("{not json")
    with pytest.raises(FormatError, match="not valid JSON"):
        open_dataset(tmp_path, "train")
    (tmp_path / formats.INDEX_NAME).write_text(json.dumps({"format": "semantickitti"}))
    with pytest.raises(FormatError, match="missing field"):
        open_dataset(tmp_path, "train")


def test_real_semantickitti_scans(real_root):
    bins = sorted(real_root.glob("sequences/*/velodyne/*.bin"))
    assert len(bins) == 4
    for b in bins:
        scan = formats.read_semantickitti(b)
        assert 100_000 < len(scan) < 130_000
        assert scan.semantic is not None and scan.semantic.shape == (len(scan),)
        assert 0 <= scan.remission.min() and scan.remission.max() <= 1.0
    data = open_dataset(real_root, "val")  # sequence 08
    assert data.format == "semantickitti" and len(data) == 1
    assert data[0].semantic is not None
