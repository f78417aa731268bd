import json

import numpy as np
import pytest

from real_mini.cli import main
from real_mini.data import formats
from real_mini.data.dataset import open_dataset, parse_splits, write_kitti_index
from real_mini.data.scan import Scan
from real_mini.errors import ConfigError, FormatError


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


def _kitti_root(tmp_path, sequences):
    rng = np.random.default_rng(0)
    for seq in sequences:
        for frame in range(2):
            pts = rng.uniform(-20, 20, (50, 4)).astype(np.float32)
            pts[:, 3] = rng.uniform(0, 1, 50)
            formats.write_semantickitti(tmp_path, seq, frame, Scan(
                pts, semantic=np.full(50, 40, np.uint32), instance=np.zeros(50, np.uint32)))
    return tmp_path


def test_parse_splits_ranges_lists_and_default_test():
    splits = parse_splits(["train=00-02,05", "val=08"])
    assert splits == {"train": ["00", "01", "02", "05"], "val": ["08"], "test": ["08"]}
    assert parse_splits(["train=3", "val=4", "test=5"])["test"] == ["05"]
    for bad, match in ((["train=00-0x", "val=08"], "not a sequence number"),
                       (["train=05-02", "val=08"], "not a sequence number"),
                       (["dev=00", "val=08"], "NAME=SEQUENCES"),
                       (["train=00", "train=01", "val=08"], "twice"),
                       (["train=00"], "no val split")):
        with pytest.raises(ConfigError, match=match):
            parse_splits(bad)


def test_written_index_decides_the_splits_and_is_not_overwritten(tmp_path):
    root = _kitti_root(tmp_path, ["00", "01", "08"])
    assert len(open_dataset(root, "train")) == 4  # no index: the paper's splits, where present
    write_kitti_index(root, parse_splits(["train=01", "val=00"]))
    assert open_dataset(root, "train").names() == ["01/000000", "01/000001"]
    assert open_dataset(root, "test").names() == ["00/000000", "00/000001"]
    with pytest.raises(ConfigError, match="exists.*--force"):
        write_kitti_index(root, parse_splits(["train=08", "val=00"]))
    assert open_dataset(root, "train").names()[0] == "01/000000"  # left as it was
    write_kitti_index(root, parse_splits(["train=08", "val=00"]), force=True)
    assert open_dataset(root, "train").names()[0] == "08/000000"
    with pytest.raises(FormatError, match="no velodyne/ folder for sequences 09"):
        write_kitti_index(root, parse_splits(["train=09", "val=00"]), force=True)


def test_index_command_prints_and_writes_the_splits(tmp_path, capsys):
    root = _kitti_root(tmp_path, ["00", "08"])
    assert main(["index", str(root), "--splits", "train=00", "val=08"]) == 0
    out = capsys.readouterr().out
    assert "train: 2 scans (sequence 00)" in out and "test: 2 scans (sequence 08)" in out
    assert main(["index", str(root), "--splits", "train=08", "val=00"]) == 2
    assert "--force" in capsys.readouterr().err
