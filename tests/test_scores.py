"""Unknown scores are a registry: a new baseline is one entry, and every table takes it."""

import json

import numpy as np
import pytest
import torch

from real_mini.evaluation import scores as scores_mod
from real_mini.evaluation.evaluate import predict_scan, table1_markdown
from real_mini.evaluation.report import evaluate_oseg
from real_mini.evaluation.scores import SCORES, UnknownScore, names_for, register
from real_mini.training.trainer import TrainConfig, train

SMALL = {"widths": [8, 16], "feat_dim": 16}


@pytest.fixture
def entropy():
    score = register(UnknownScore("entropy", "Entropy", "closed",
                                  lambda s: -(s.probs() * s.probs().log()).sum(1)))
    yield score
    SCORES.pop("entropy")


def test_the_paper_methods_are_registered_in_table_order():
    assert list(SCORES) == ["closed", "upper", "msp", "maxlogit", "mcdropout", "real"]
    assert names_for("closed") == ["closed", "msp", "maxlogit", "mcdropout"]
    assert names_for("open") == ["real"] and names_for("upper") == ["upper"]
    with pytest.raises(ValueError, match="already registered"):
        register(SCORES["msp"])


def test_a_registered_score_reaches_evaluation_and_table_1(entropy, tiny_world, tmp_path):
    closed = train(TrainConfig(stage="closed", data=str(tiny_world), out=str(tmp_path / "c"),
                               epochs=1, max_scans=1, model=SMALL))
    from real_mini.data.dataset import open_dataset
    from real_mini.model.network import load_checkpoint

    model, _ = load_checkpoint(closed)
    scan = open_dataset(tiny_world, "test")[0]
    r = predict_scan(model, scan, "entropy", model.config.num_classes)
    assert r["score"].shape == (len(scan),) and np.isfinite(r["score"]).all()
    assert (r["score"] >= -1e-6).all()
    out = evaluate_oseg(str(tiny_world), "kitti", str(tmp_path / "eval"), str(closed))
    assert "entropy" in out["results"]["kitti"]
    assert "| Entropy |" in out["markdown"] and "| Entropy |" in table1_markdown(out["results"])
    assert torch.is_tensor(SCORES["entropy"].fn(scores_mod.ScanOutput(
        model, model.forward_scan(scan.points)[0], None, None, 18)))


def test_scores_from_one_forward_pass_equal_one_method_at_a_time(tiny_world, tmp_path):
    from real_mini.data.dataset import open_dataset
    from real_mini.data.taxonomy import get_split
    from real_mini.evaluation.evaluate import evaluate_method, evaluate_methods
    from real_mini.model.network import load_checkpoint

    closed = train(TrainConfig(stage="closed", data=str(tiny_world), out=str(tmp_path / "c"),
                               epochs=1, max_scans=1, model=SMALL))
    model, _ = load_checkpoint(closed)
    split = get_split("kitti")
    val, test = open_dataset(tiny_world, "val"), open_dataset(tiny_world, "test")
    methods = names_for("closed")
    together = evaluate_methods(model, val, test, split, methods, max_scans=2)
    for method in methods:
        row, c = evaluate_method(model, val, test, split, method, max_scans=2)
        # json: a NaN metric (no novel point in a tiny split) equals itself
        assert json.dumps(together[method][0], sort_keys=True) == json.dumps(row, sort_keys=True)
        np.testing.assert_array_equal(together[method][1].score, c.score)


def test_fig5_boxes_the_novel_objects_on_every_panel(tiny_world):
    from matplotlib.patches import Rectangle

    from real_mini.data.dataset import model_labels, most_novel_scan, novel_objects, open_dataset
    from real_mini.data.taxonomy import UNKNOWN, get_split
    from real_mini.experiments.comparison import comparison_figure
    from real_mini.model.network import ModelConfig, RealNet

    split = get_split("kitti")
    test = open_dataset(tiny_world, "test")
    scan = test[most_novel_scan(test, split)]
    objects = novel_objects(scan, split)
    novel = model_labels(scan, split, "eval") == UNKNOWN
    # every novel point with an instance id is in exactly one object
    found = np.concatenate(objects["other-vehicle"])
    assert len(found) == len(set(found)) and novel[found].all() and len(found) > 0
    model = RealNet(ModelConfig(num_classes=split.num_old, num_redundant=3, **SMALL)).eval()
    fig = comparison_figure(model, model, scan, split)
    boxes = [sum(isinstance(p, Rectangle) for p in ax.patches) for ax in fig.axes if ax.images]
    assert len(boxes) == 4 and min(boxes) >= 1


def test_scan_thresholds_flag_the_recall_asked_even_with_tied_scores():
    from real_mini.experiments.comparison import scan_thresholds

    novel = np.array([True] * 4 + [False] * 4)
    scores = {"a": np.array([0.9, 0.8, 0.2, 0.1, 0.5, 0.0, 0.0, 0.0]),
              "tied": np.array([1.0, 1.0, 1.0, 0.3, 1.0, 0.0, 0.0, 0.0])}
    th = scan_thresholds(scores, novel, 0.5)
    assert np.mean(scores["a"][novel] >= th["a"]) == 0.5 and th["a"] == 0.8
    assert np.mean(scores["tied"][novel] >= th["tied"]) == 0.75  # ties: at least the recall
    with pytest.raises(ValueError, match="no novel point"):
        scan_thresholds(scores, np.zeros(8, dtype=bool))


def test_typical_scan_is_nearest_both_split_aurocs_among_large_objects():
    """Fig. 5's scan: neither method's best scan, but the one most like the whole split."""
    from real_mini.data.taxonomy import UNKNOWN
    from real_mini.evaluation.evaluate import Collected
    from real_mini.experiments.comparison import typical_scan_of

    rng = np.random.default_rng(0)
    sizes = [400, 400, 300, 400, 200, 400]  # labelled points per scan
    # per scan: novel points, and how far each score lifts them over the rest (AUROC)
    kinds = [(0, 0, 0), (200, 3.0, 3.0),  # no novel point / MSP's best
             (120, 0.0, 0.5), (100, 0.3, 2.0), (5, 0.3, 2.0), (5, 0.3, 2.0)]
    target, score = [], {"msp": [], "real": []}
    for n, (k, a, b) in zip(sizes, kinds, strict=True):
        novel = np.arange(n) < k
        target.append(np.where(novel, UNKNOWN, 1))
        for method, lift in (("msp", a), ("real", b)):
            score[method].append(rng.normal(size=n) + novel * lift)
    target = np.concatenate(target)
    msp, real = (Collected(target, np.ones_like(target), np.concatenate(score[m]),
                           np.array(sizes)) for m in ("msp", "real"))
    assert [len(c.target) for c in msp.per_scan()] == sizes
    # scan 3 is like the split on both scores; scans 4 and 5 too, but their objects are small
    assert typical_scan_of(msp, real) == 3
    with pytest.raises(ValueError, match="scan boundaries"):
        Collected(target, target, target).per_scan()


def test_top_ranked_takes_the_k_highest_scored_points_only():
    from real_mini.experiments.comparison import top_ranked

    score = np.array([0.9, 0.1, 0.8, 0.95, 0.3])
    scored = np.array([True, True, True, False, True])  # the 0.95 point has no label
    assert top_ranked(score, scored, 2).tolist() == [True, False, True, False, False]
    assert top_ranked(score, scored, 0).sum() == 0


def test_score_rank_figure_gives_each_score_the_novel_points_budget(tiny_world):
    from real_mini.data.dataset import most_novel_scan, open_dataset
    from real_mini.data.taxonomy import get_split
    from real_mini.experiments.comparison import score_rank_figure
    from real_mini.model.network import ModelConfig, RealNet

    split = get_split("kitti")
    test = open_dataset(tiny_world, "test")
    scan = test[most_novel_scan(test, split)]
    model = RealNet(ModelConfig(num_classes=split.num_old, num_redundant=3, **SMALL)).eval()
    fig = score_rank_figure(model, model, scan, split)
    titles = [ax.get_title() for ax in fig.axes if ax.images]
    assert len(titles) == 3 and "novel points" in titles[0]
    k = titles[0].split(": ")[1].split(" ")[0]
    assert all(f"its {k} most unknown points" in t for t in titles[1:])
