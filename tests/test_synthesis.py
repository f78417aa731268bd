import numpy as np
import pytest

from real_mini.data.taxonomy import UNKNOWN
from real_mini.errors import ConfigError
from real_mini.training.synthesis import GROW, SHRINK, synthesize_unknowns

CAR, ROAD, TRUCK = 1, 9, 4


def _scene(n_cars=40, per=50, seed=0):
    r = np.random.default_rng(seed)
    pts, lab, ins = [], [], []
    for k in range(n_cars):
        c = r.uniform(-30, 30, 3)
        c[2] = 0.8
        pts.append(c + r.normal(scale=[2.0, 0.9, 0.7], size=(per, 3)))
        lab.append(np.full(per, CAR))
        ins.append(np.full(per, 70000 + k))  # full-width ids, all > 16 bits
    pts.append(r.uniform(-40, 40, (500, 3)) * [1, 1, 0])
    lab.append(np.full(500, ROAD))
    ins.append(np.zeros(500, int))
    pts.append(r.normal(size=(60, 3)))
    lab.append(np.full(60, TRUCK))
    ins.append(np.full(60, 99))
    p = np.concatenate(pts)
    points = np.concatenate([p, r.random((len(p), 1))], 1).astype(np.float32)
    return points, np.concatenate(lab).astype(np.int64), np.concatenate(ins).astype(np.uint32)


def _spread(p):
    xyz = p[:, :3].astype(np.float64)
    return np.linalg.norm(xyz - xyz.mean(0))


def test_only_ksyn_instances_are_resized_and_labelled_unknown(rng):
    pts, lab, ins = _scene()
    res = synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=0.5)
    assert res.mask.any()
    assert np.all(lab[res.mask] == CAR)
    assert np.all(res.labels[res.mask] == UNKNOWN)
    np.testing.assert_array_equal(res.labels[~res.mask], lab[~res.mask])
    np.testing.assert_array_equal(res.points[~res.mask], pts[~res.mask])
    # whole instances are picked, never parts of one
    for i in np.unique(ins[res.mask]):
        assert res.mask[ins == i].all()
    # remission is untouched
    np.testing.assert_array_equal(res.points[:, 3], pts[:, 3])


def test_scale_ranges_and_selection_rate():
    scales, picked = [], []
    for seed in range(30):
        pts, lab, ins = _scene(seed=seed)
        res = synthesize_unknowns(pts, lab, ins, [CAR], np.random.default_rng(seed), p_syn=0.5)
        scales += res.scales.tolist()
        picked.append(len(np.unique(ins[res.mask])) / 40)
        # measured scale of each instance = spread ratio around its centre
        for i in np.unique(ins[res.mask]):
            m = ins == i
            ratio = _spread(res.points[m]) / _spread(pts[m])
            in_shrink = SHRINK[0] - 1e-4 <= ratio <= SHRINK[1] + 1e-4
            assert in_shrink or GROW[0] - 1e-4 <= ratio <= GROW[1] + 1e-4
    s = np.array(scales)
    assert np.all(((s >= SHRINK[0]) & (s <= SHRINK[1])) | ((s >= GROW[0]) & (s <= GROW[1])))
    assert 0.3 < np.mean(s > 1) < 0.7
    assert abs(np.mean(picked) - 0.5) < 0.05


def test_min_points_and_p_syn_edges(rng):
    pts, lab, ins = _scene(per=10)
    assert not synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=1.0, min_points=20).mask.any()
    assert synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=1.0, min_points=5).mask.sum() == 400
    assert not synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=0.0).mask.any()
    with pytest.raises(ConfigError):
        synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=1.5)
    with pytest.raises(ConfigError):
        synthesize_unknowns(pts, lab, ins, [CAR], rng, mode="magic")


def test_ground_aware_keeps_objects_on_the_ground(rng):
    pts, lab, ins = _scene()
    plain = synthesize_unknowns(pts, lab, ins, [CAR], np.random.default_rng(1), p_syn=1.0)
    ground = synthesize_unknowns(pts, lab, ins, [CAR], np.random.default_rng(1), p_syn=1.0,
                                 mode="ground")
    for i in np.unique(ins[ground.mask]):
        m = ins == i
        assert np.isclose(ground.points[m, 2].min(), pts[m, 2].min(), atol=1e-4)
    # the plain rescale moves the lowest point (objects float or sink)
    moved = [abs(plain.points[ins == i, 2].min() - pts[ins == i, 2].min())
             for i in np.unique(ins[plain.mask])]
    assert max(moved) > 0.1


def test_full_width_instance_ids_are_not_merged(rng):
    pts, lab, ins = _scene(n_cars=2)
    ins[lab == CAR] = np.where(ins[lab == CAR] == 70000, 70000, 70000 + 256)  # same low 8 bits
    res = synthesize_unknowns(pts, lab, ins, [CAR], np.random.default_rng(5), p_syn=1.0)
    s1 = _spread(res.points[ins == 70000]) / _spread(pts[ins == 70000])
    s2 = _spread(res.points[ins == 70256]) / _spread(pts[ins == 70256])
    assert not np.isclose(s1, s2)  # two objects, two independent scales
