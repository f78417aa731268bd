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


def test_scale_ranges_are_respected_and_instances_name_the_resized_objects(rng):
    pts, lab, ins = _scene()
    res = synthesize_unknowns(pts, lab, ins, [CAR], rng, p_syn=1.0, shrink=(0.6, 0.7),
                              grow=(2.0, 2.1))
    assert np.all(((res.scales >= 0.6) & (res.scales <= 0.7))
                  | ((res.scales >= 2.0) & (res.scales <= 2.1)))
    assert len(res.instances) == len(res.scales) == 40
    assert set(np.unique(ins[res.mask])) == set(res.instances.tolist())
    for inst, s in zip(res.instances, res.scales, strict=True):
        m = ins == inst
        assert _spread(res.points[m]) / _spread(pts[m]) == pytest.approx(s, rel=1e-4)


@pytest.mark.parametrize("shrink,grow", [((0.0, 0.5), GROW), ((0.5, 0.4), GROW),
                                         (SHRINK, (3.0, 1.5))])
def test_a_bad_scale_range_is_refused(rng, shrink, grow):
    pts, lab, ins = _scene()
    with pytest.raises(ConfigError, match="range"):
        synthesize_unknowns(pts, lab, ins, [CAR], rng, shrink=shrink, grow=grow)


def test_resize_objects_ground_mode_keeps_the_lowest_point():
    from real_mini.training.synthesis import resize_objects

    pts, lab, ins = _scene(n_cars=3)
    idx = np.flatnonzero(ins >= 70000)
    group = (ins[idx] - 70000).astype(np.int64)
    for mode in ("plain", "ground"):
        out = resize_objects(pts, idx, group, np.array([0.5, 2.0, 3.0]), mode)
        for k in range(3):
            m = ins == 70000 + k
            shift = out[m, 2].min() - pts[m, 2].min()
            if mode == "ground":
                assert shift == pytest.approx(0.0, abs=1e-5)
            else:  # about the mean: shrunk floats, grown sinks
                assert (shift > 0) == (k == 0)
        assert np.array_equal(out[~np.isin(np.arange(len(pts)), idx)],
                              pts[~np.isin(np.arange(len(pts)), idx)])


def test_the_toy_resizes_cars_by_the_papers_factors():
    from real_mini.experiments.course import toy2d

    data = toy2d.make_toy(per_class=50, seed=0)
    xy, labels, mask = toy2d.resize_objects(data, np.random.default_rng(0), p_syn=1.0)
    assert np.array_equal(mask, data.labels == 1) and np.all(labels[mask] == UNKNOWN)
    shift = np.exp((xy - data.xy)[mask])
    assert np.allclose(shift[:, 0], shift[:, 1], rtol=1e-4)  # one factor per object
    s = shift[:, 0]
    assert np.all(((s >= SHRINK[0] - 1e-4) & (s <= SHRINK[1] + 1e-4))
                  | ((s >= GROW[0] - 1e-4) & (s <= GROW[1] + 1e-4)))
