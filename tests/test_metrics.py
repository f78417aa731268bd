import numpy as np
import pytest
from sklearn.metrics import (
    auc,
    average_precision_score,
    jaccard_score,
    precision_recall_curve,
    roc_auc_score,
    roc_curve,
)
from sklearn.metrics import confusion_matrix as sk_confusion

from real_mini.evaluation.metrics import (
    bootstrap_miou,
    bootstrap_open_set,
    confusion_matrix,
    iou_per_class,
    miou,
    open_set_metrics,
    percentile_interval,
    pick_threshold,
    scan_draws,
    unknown_prf,
)


def test_hand_computed_case():
    # scores: unknown points 0.9, 0.4; known points 0.8, 0.1
    y = np.array([1, 0, 1, 0], bool)
    s = np.array([0.9, 0.8, 0.4, 0.1])
    m = open_set_metrics(y, s)
    assert m["auroc"] == pytest.approx(0.75)
    # PR points: (r=.5,p=1), (r=.5,p=.5), (r=1,p=2/3), (r=1,p=.5); AP = .5*1 + .5*(2/3)
    assert m["aupr_ap"] == pytest.approx(0.5 + 0.5 * 2 / 3)
    assert m["fpr95"] == pytest.approx(0.5)


@pytest.mark.parametrize("seed", range(4))
def test_against_scikit_learn_with_ties(seed):
    r = np.random.default_rng(seed)
    y = r.random(3000) < 0.08
    s = np.round(r.random(3000) + 0.6 * y, 2)  # rounding creates many ties
    m = open_set_metrics(y, s)
    p, rc, _ = precision_recall_curve(y, s)
    fpr, tpr, _ = roc_curve(y, s, drop_intermediate=False)
    assert m["auroc"] == pytest.approx(roc_auc_score(y, s))
    assert m["aupr"] == pytest.approx(auc(rc, p))
    assert m["aupr_ap"] == pytest.approx(average_precision_score(y, s))
    assert m["fpr95"] == pytest.approx(fpr[np.searchsorted(tpr, 0.95)])


def test_confusion_and_miou_against_scikit_learn():
    r = np.random.default_rng(0)
    t = r.integers(-1, 5, 2000)
    p = np.where(r.random(2000) < 0.7, t, r.integers(0, 5, 2000)).clip(0)
    conf = confusion_matrix(t, p, 5)
    keep = t >= 0
    np.testing.assert_array_equal(conf, sk_confusion(t[keep], p[keep], labels=range(5)))
    np.testing.assert_allclose(iou_per_class(conf), jaccard_score(t[keep], p[keep], average=None,
                                                                  labels=range(5)))
    assert miou(conf, [1, 2]) == pytest.approx(np.mean(iou_per_class(conf)[[1, 2]]))


def test_absent_class_is_skipped_not_zero():
    conf = confusion_matrix(np.array([0, 0, 1]), np.array([0, 0, 1]), 3)
    assert np.isnan(iou_per_class(conf)[2])
    assert miou(conf, [0, 1, 2]) == 1.0


def test_threshold_picking_and_prf():
    y = np.array([0, 0, 0, 1, 1, 0, 1], bool)
    s = np.array([0.1, 0.2, 0.3, 0.7, 0.8, 0.6, 0.9])
    th = pick_threshold(y, s, "f1")
    assert th == pytest.approx(0.7)
    assert unknown_prf(y, s >= th) == {"precision": 1.0, "recall": 1.0, "iou": 1.0}
    assert pick_threshold(y, s, "tpr", 0.95) == pytest.approx(0.7)


def test_degenerate_inputs_give_nan():
    m = open_set_metrics(np.zeros(5, bool), np.arange(5.0))
    assert all(np.isnan(v) for v in m.values())


def test_out_of_range_predictions_are_refused_not_folded_into_other_rows():
    with pytest.raises(ValueError, match="predictions must be in"):
        confusion_matrix(np.array([0, 1]), np.array([0, 2]), 2)


def test_threshold_of_passes_the_target_tpr():
    """The open-world loop's recall-oriented λ_th: the score flagging that share of the
    val unknowns, not the best-F1 one."""
    from real_mini.data.taxonomy import UNKNOWN
    from real_mini.evaluation.evaluate import Collected, threshold_of

    rng = np.random.default_rng(0)
    target = np.where(rng.random(2000) < 0.1, UNKNOWN, 1)
    score = np.where(target == UNKNOWN, rng.normal(0.6, 0.2, 2000), rng.normal(0.3, 0.2, 2000))
    c = Collected(target=target, pred=np.ones_like(target), score=score)
    for tpr in (0.5, 0.7, 0.95):
        th = threshold_of(c, "tpr", tpr)
        recall = float(np.mean(score[target == UNKNOWN] >= th))
        assert tpr <= recall < tpr + 0.02


def _scans(rng: np.random.Generator, n: int, k: int = 5) -> np.ndarray:
    """(n, k, k) per-scan confusions of a noisy classifier over classes 0-3; class 3 only
    in every third scan, class 4 (ground truth and prediction) only in the first."""
    out = np.zeros((n, k, k), np.int64)
    for i in range(n):
        target = rng.integers(0, 3 + (i % 3 == 0), 200)
        pred = np.where(rng.random(200) < 0.7, target, rng.integers(0, 4, 200))
        if i == 0:
            target[:10], pred[:10] = 4, 4
        out[i] = confusion_matrix(target, pred, k)
    return out


def test_bootstrap_miou_is_miou_of_each_resample():
    """Each bootstrap sample is metrics.miou of the summed confusions of the drawn scans, and
    every model is scored on the same draw."""
    rng = np.random.default_rng(1)
    a, b = _scans(rng, 7), _scans(rng, 7)
    classes = [1, 2, 3, 4]  # 4 is absent from every draw without scan 0: left out there
    samples = bootstrap_miou([a, b], classes, n_boot=50, seed=3)
    counts = np.random.default_rng(3).multinomial(7, np.full(7, 1 / 7), size=50)
    assert (counts[:, 0] == 0).any()
    for row, c in zip(samples, counts, strict=True):
        assert row[0] == pytest.approx(miou(np.tensordot(c, a, 1), classes))
        assert row[1] == pytest.approx(miou(np.tensordot(c, b, 1), classes))


def test_bootstrap_interval_holds_the_estimate_and_narrows_with_more_scans():
    rng = np.random.default_rng(0)
    few = _scans(rng, 8)
    many = np.concatenate([few] * 6)
    point = miou(few.sum(0), [1, 2, 3])
    lo, hi = percentile_interval(bootstrap_miou([few], [1, 2, 3])[:, 0])
    lo6, hi6 = percentile_interval(bootstrap_miou([many], [1, 2, 3])[:, 0])
    assert lo < point < hi and lo6 < point < hi6
    assert hi6 - lo6 < 0.6 * (hi - lo)  # about 1 / sqrt(6) of the width
    same = np.stack([few[0]] * 5)  # identical scans: nothing to resample
    assert percentile_interval(bootstrap_miou([same], [1, 2])[:, 0]) == pytest.approx(
        (miou(same.sum(0), [1, 2]),) * 2)


def test_a_paired_change_of_a_model_against_itself_is_exactly_zero():
    from real_mini.data.taxonomy import get_split
    from real_mini.evaluation.evaluate import il_scores
    from real_mini.evaluation.intervals import il_change

    split = get_split("kitti")
    k = 1 + split.num_old + 1
    rng = np.random.default_rng(2)
    scans = np.stack([confusion_matrix(t := rng.integers(0, k, 300),
                                       np.where(rng.random(300) < 0.6, t, 1), k)
                      for _ in range(6)])
    assert il_change(scans, scans, split) == {"miou": 0.0, "interval": [0.0, 0.0]}
    row = il_scores(scans, split, intervals=True)
    for key in ("miou", "miou_old", "miou_novel"):
        lo, hi = row["interval"][key]
        assert lo - 0.01 <= row[key] <= hi + 0.01  # rounded to 0.01


def test_il_share_is_the_paired_ratio_of_mean_novel_ious():
    from real_mini.data.taxonomy import get_split
    from real_mini.evaluation.intervals import il_share

    split = get_split("kitti")
    k = 1 + split.num_old + 1
    novel = [k - 1]
    rng = np.random.default_rng(4)
    truth = [rng.integers(0, k, 400) for _ in range(8)]

    def scans(right: float) -> np.ndarray:
        return np.stack([confusion_matrix(t, np.where(rng.random(400) < right, t, 1), k)
                         for t in truth])

    upper, model = scans(0.9), scans(0.5)
    share = il_share(upper, model, split)
    assert share["share"] == pytest.approx(
        100 * miou(model.sum(0), novel) / miou(upper.sum(0), novel), abs=0.05)
    lo, hi = share["interval"]
    assert lo < share["share"] < hi < 100
    # against itself every resample gives exactly 1: the shared noise cancels
    assert il_share(upper, upper, split) == {"share": 100.0, "interval": [100.0, 100.0]}
    # an upper bound that gets no novel point right has no share to take
    blind = upper.copy()
    blind[:, k - 1, k - 1] = 0
    assert il_share(blind, model, split) == {}
    with pytest.raises(ValueError, match="same novel classes"):
        il_share(upper, model[:, :-1, :-1], split)


def _score_scans(rng: np.random.Generator, n: int, size: int = 4000,
                 share: tuple[float, float] = (0.01, 0.05)):
    """n scans of labels (a ``share`` of them unknown) and two scores: a good one with many
    ties (rounded to 0.01) and a weak continuous one."""
    unknown, good, weak = [], [], []
    for _ in range(n):
        u = rng.random(size) < rng.uniform(*share)
        unknown.append(u)
        good.append(np.round(rng.normal(2.0 * u, 1.0), 2))
        weak.append(rng.normal(0.5 * u, 1.0))
    return unknown, [good, weak]


def _flat(unknown: list[np.ndarray], scores: list[list[np.ndarray]]):
    """The per-scan arrays of _score_scans in bootstrap_open_set's layout."""
    return (np.concatenate(unknown), [np.concatenate(sc) for sc in scores],
            np.array([len(u) for u in unknown]))


def test_binned_open_set_curve_is_close_to_the_exact_one():
    """With every scan drawn once, the binned AUPR / AUROC are those of open_set_metrics up
    to the ties the levels add; with as many levels as points they are exact."""
    ones = np.ones((1, 6))
    # few unknowns (each about its own level), then many unknowns to every level
    for share, levels, tol in (((0.01, 0.05), 1024, 0.003), ((0.2, 0.4), 1024, 0.003),
                               ((0.2, 0.4), 16, 0.03), ((0.01, 0.05), 24000, 1e-9)):
        unknown, scores = _score_scans(np.random.default_rng(0), 6, share=share)
        b = bootstrap_open_set(*_flat(unknown, scores), counts=ones, levels=levels)
        for m, sc in enumerate(scores):
            exact = open_set_metrics(np.concatenate(unknown), np.concatenate(sc))
            assert b["auroc"][0, m] == pytest.approx(exact["auroc"], abs=tol)
            assert b["aupr"][0, m] == pytest.approx(exact["aupr"], abs=tol)


def test_open_set_bootstrap_resamples_scans_like_the_miou_bootstrap():
    """Resample b counts each scan as often as bootstrap_miou's draw b does: its metrics are
    those of the split with each scan repeated that often; a draw without unknowns is NaN."""
    rng = np.random.default_rng(1)
    unknown, scores = _score_scans(rng, 5, 600)
    unknown[0][:] = True  # every unknown point lies in scan 0, the only unknowns left
    for u in unknown[1:]:
        u[:] = False
    b = bootstrap_open_set(*_flat(unknown, scores), n_boot=40, seed=3, levels=10_000)
    counts = scan_draws(5, n_boot=40, seed=3)  # the draws of bootstrap_miou too
    assert (counts[:, 0] == 0).any() and (counts[:, 0] > 0).any()
    for row, c in enumerate(counts):
        if c[0] == 0:
            assert np.isnan(b["aupr"][row]).all() and np.isnan(b["auroc"][row]).all()
            continue
        for m, sc in enumerate(scores):
            u, v = (np.concatenate([np.tile(a[i], c[i]) for i in range(5)]) for a in (unknown, sc))
            exact = open_set_metrics(u, v)
            assert b["auroc"][row, m] == pytest.approx(exact["auroc"], abs=1e-9)
            assert b["aupr"][row, m] == pytest.approx(exact["aupr"], abs=1e-9)


def test_open_set_bootstrap_refuses_scores_that_do_not_match_the_scans():
    unknown, (good, _) = _score_scans(np.random.default_rng(2), 3, 50)
    u, (g,), sizes = _flat(unknown, [good])
    with pytest.raises(ValueError, match="one value per labelled point"):
        bootstrap_open_set(u, [g[:-10]], sizes)  # a score shorter than the labels
    with pytest.raises(ValueError, match="scan_sizes must add up"):
        bootstrap_open_set(u, [g], sizes[:2])  # the sizes of two of the three scans
    with pytest.raises(ValueError, match="counts must be"):
        bootstrap_open_set(u, [g], sizes, counts=np.ones((2, 4)))
    with pytest.raises(ValueError, match="levels"):
        bootstrap_open_set(u, [g], sizes, levels=1)


def test_table1_intervals_hold_the_rows_and_compare_real_with_the_best_baseline():
    from real_mini.data.taxonomy import UNKNOWN, get_split
    from real_mini.evaluation.evaluate import Collected, old_class_confusion
    from real_mini.evaluation.intervals import table1_intervals

    split = get_split("kitti")
    rng = np.random.default_rng(4)
    unknown, (good, weak) = _score_scans(rng, 8, 2000)
    sizes = np.array([len(u) for u in unknown])
    target = np.where(np.concatenate(unknown), UNKNOWN, rng.integers(1, 3, sizes.sum()))
    pred = np.where(rng.random(len(target)) < 0.7, target, 3)  # M_c: 70 % of points right
    better = np.where(rng.random(len(target)) < 0.9, target, 3)  # M_o: 90 %
    collected = {m: Collected(target, pred, np.concatenate(sc), sizes)
                 for m, sc in (("msp", weak), ("maxlogit", weak))}
    collected["real"] = Collected(target, better, np.concatenate(good), sizes)
    collected["closed"] = Collected(target, pred, np.zeros(len(target)), sizes)
    rows = {m: {k: 100 * v for k, v in open_set_metrics(target == UNKNOWN, c.score).items()}
            for m, c in collected.items()}
    for m, c in collected.items():
        rows[m]["miou_old"] = 100 * miou(old_class_confusion(c, split), [1, 2, 3])
    out = table1_intervals(rows, collected, split)
    assert set(out["rows"]) == {"msp", "maxlogit", "real"}  # the closed-set row has no score
    for m, iv in out["rows"].items():
        for k in ("aupr", "auroc"):
            assert iv[k][0] <= rows[m][k] <= iv[k][1]
    vs = out["real_vs_best"]
    assert vs["baselines"] == ["msp", "maxlogit"]
    assert vs["aupr_ratio"] == pytest.approx(rows["real"]["aupr"] / rows["msp"]["aupr"], abs=1e-3)
    assert vs["aupr_ratio_interval"][0] > 1.0 and vs["auroc_margin_interval"][0] > 0
    assert vs["auroc_margin_interval"][0] <= vs["auroc_margin"] <= vs["auroc_margin_interval"][1]
    # mIoU_old: the exact number inside its interval, REAL's gain over M_c paired
    for m in ("closed", "real"):
        lo, hi = out["miou_old"][m]
        assert lo <= rows[m]["miou_old"] <= hi
    ch = out["real_vs_closed"]
    assert ch["miou_old_change"] == pytest.approx(
        rows["real"]["miou_old"] - rows["closed"]["miou_old"], abs=0.01)
    assert 0 < ch["interval"][0] <= ch["miou_old_change"] <= ch["interval"][1]
    shifted = dict(collected, real=Collected(target[::-1], pred, collected["real"].score, sizes))
    with pytest.raises(ValueError, match="same test points"):
        table1_intervals(rows, shifted, split)
    # no unknown point: AUPR / AUROC are undefined, the old classes' intervals remain
    known = {m: Collected(np.ones_like(target), pred, c.score, sizes) for m, c in collected.items()}
    known_rows = {m: dict(r, miou_old=100 * miou(old_class_confusion(known[m], split), [1, 2, 3]))
                  for m, r in rows.items()}
    out = table1_intervals(known_rows, known, split)
    assert set(out) == {"miou_old", "real_vs_closed"}
    for m in ("closed", "real"):
        lo, hi = out["miou_old"][m]
        assert lo <= known_rows[m]["miou_old"] <= hi
    from real_mini.evaluation.intervals import intervals_markdown

    md = intervals_markdown({"table1": known_rows, "table1_intervals": out}, "val")
    assert "AUPR" not in "\n".join(md)
    assert md[0].startswith("Val mIoU_old on 1,000 resamples of the val scans") and "M_c" in md[0]
