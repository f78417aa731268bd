import numpy as np

from real_mini.data.labels import labels_fingerprint, load_labels, save_labels
from real_mini.data.scan import Scan
from real_mini.data.taxonomy import IGNORE, NUSCENES_SPLIT
from real_mini.evaluation.discovery import (
    discover_unknowns,
    discovery_recall,
    simulate_annotator,
)

BARRIER, CAR, ROAD = 9, 17, 24  # nuScenes general-class raw ids


def _scene():
    r = np.random.default_rng(0)
    barrier = r.normal([10, 0, 0.5], 0.3, (80, 3))
    car = r.normal([-10, 5, 0.8], 0.4, (120, 3))
    road = np.c_[r.uniform(-30, 30, (400, 2)), np.zeros(400)]
    xyz = np.concatenate([barrier, car, road])
    sem = np.r_[np.full(80, BARRIER), np.full(120, CAR), np.full(400, ROAD)].astype(np.uint32)
    inst = np.r_[np.full(80, 5), np.full(120, 6), np.zeros(400)].astype(np.uint32)
    pts = np.c_[xyz, np.full(len(xyz), 0.3)].astype(np.float32)
    return Scan(pts, sem, inst)


def test_clusters_become_objects_and_only_the_new_class_is_annotated():
    scan = _scene()
    flagged = np.zeros(len(scan), bool)
    flagged[:60] = True  # most of the barrier
    flagged[80:200] = True  # the car (a false alarm)
    objects = discover_unknowns(scan.xyz, flagged, eps=1.0, min_points=10)
    assert len(objects) == 2
    assert np.all(objects[1].box_min <= scan.xyz[objects[1].indices].min(0))
    labels = simulate_annotator(scan, objects, NUSCENES_SPLIT, step=1)
    barrier_id = NUSCENES_SPLIT.num_old + 1
    # the whole barrier instance is labelled, even its points the model missed
    assert np.all(labels[:80] == barrier_id)
    assert np.all(labels[80:] == IGNORE)  # the car and the road get nothing
    rec = discovery_recall(scan, objects, NUSCENES_SPLIT)
    assert rec["novel_objects"] == 1 and rec["found"] == 1 and rec["false_objects"] == 1


def test_nothing_flagged_means_nothing_found():
    scan = _scene()
    assert discover_unknowns(scan.xyz, np.zeros(len(scan), bool)) == []


def test_label_files_round_trip(tmp_path):
    labels = {"00/000001": np.array([1, -1, 3])}
    back = load_labels(save_labels(tmp_path / "l.npz", labels))
    np.testing.assert_array_equal(back["00/000001"], labels["00/000001"])


def test_label_digests_follow_the_labels_and_bad_files_are_named(tmp_path):
    import pytest

    from real_mini.errors import FormatError

    a = {"00/000001": np.array([1, -1, 3]), "00/000002": np.array([2])}
    b = dict(reversed(a.items()))
    assert labels_fingerprint(a) == labels_fingerprint(b)
    assert labels_fingerprint(a) != labels_fingerprint({**a, "00/000002": np.array([3])})
    # the same numbers split differently between scans are other labels
    assert labels_fingerprint({"s": np.array([1, 2])}) != labels_fingerprint(
        {"s": np.array([1]), "t": np.array([2])})
    path = save_labels(tmp_path / "l.npz", a)
    path.write_bytes(path.read_bytes()[:40])  # truncated
    with pytest.raises(FormatError, match="l.npz"):
        load_labels(path)
