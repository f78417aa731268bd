import dataclasses
import json

import numpy as np
import pytest
import torch

from real_mini.data.dataset import model_labels, open_dataset
from real_mini.data.taxonomy import IGNORE, NUSCENES_SPLIT, UNKNOWN
from real_mini.errors import ConfigError
from real_mini.evaluation.evaluate import il_metrics
from real_mini.evaluation.metrics import miou
from real_mini.model.network import load_checkpoint
from real_mini.training import runs
from real_mini.training import teacher as teacher_mod
from real_mini.training.incremental import (
    fit_logit_offsets,
    lwf_loss,
    merge_pseudo_labels,
    pseudo_labels,
)
from real_mini.training.trainer import Incremental, Synthesis, TrainConfig, train

SMALL = {"widths": [8, 16], "feat_dim": 16}


def test_merge_novel_gt_wins_void_stays_void_threshold():
    given = np.array([IGNORE, 13, IGNORE, IGNORE, 13, IGNORE])
    predicted = np.array([3, 5, UNKNOWN, 7, 2, 4])
    conf = np.array([0.9, 0.9, 0.9, 0.4, 0.1, 0.95])
    void = np.array([False, False, False, False, False, True])
    merged = merge_pseudo_labels(given, predicted, conf, void)
    np.testing.assert_array_equal(merged, [3, 13, IGNORE, 7, 13, IGNORE])
    strict = merge_pseudo_labels(given, predicted, conf, void, threshold=0.5)
    # low-confidence pseudo labels are dropped, but the given GT never is
    np.testing.assert_array_equal(strict, [3, 13, IGNORE, IGNORE, 13, IGNORE])


def test_lwf_loss_is_zero_for_identical_outputs_and_positive_otherwise():
    a = torch.randn(50, 6)
    assert lwf_loss(a, a.clone()).abs() < 1e-6
    assert lwf_loss(a, torch.randn(50, 6)) > 0


def test_fit_logit_offsets_removes_a_class_bias_and_never_scores_lower():
    rng = np.random.default_rng(0)
    target = rng.integers(0, 3, 3000)
    logits = np.eye(3)[target] * 2.0 + rng.normal(0, 0.6, (3000, 3))
    logits[:, 2] += 1.5  # a teacher that leans toward class 2
    b = fit_logit_offsets(logits, target)
    assert _miou(logits, target, b) > _miou(logits, target, np.zeros(3)) + 0.05
    assert b[2] - b[:2].mean() < -0.75  # the lean is (mostly) taken back
    # already unbiased: nothing to gain, and the fit never scores below b = 0
    fair = np.eye(3)[target] * 2.0 + rng.normal(0, 0.6, (3000, 3))
    assert _miou(fair, target, fit_logit_offsets(fair, target)) >= _miou(fair, target,
                                                                         np.zeros(3))


def _miou(logits, target, b):
    pred = (logits + b).argmax(1)
    return np.mean([((pred == c) & (target == c)).sum() / ((pred == c) | (target == c)).sum()
                    for c in range(logits.shape[1])])


def test_an_il_teacher_gets_val_fitted_offsets_and_m_o_none(nus, tmp_path):
    root, out, m_o = nus
    plain = _small(root, tmp_path / "plain", "incremental", init=str(m_o), step=1)
    s1 = load_checkpoint(plain)[1]
    # calibrate_il_teacher (on) leaves M_o, an OSeg model, alone
    assert s1["pseudo_logit_shift"] is None and s1["train_config"]["calibrate_il_teacher"]
    # a teacher that already knows a novel class gets one offset per known class
    s2 = _small(root, tmp_path / "cal2", "incremental", init=str(plain), step=2)
    shift = load_checkpoint(s2)[1]["pseudo_logit_shift"]
    assert len(shift) == NUSCENES_SPLIT.num_old + 1 and all(-2 <= v <= 2 for v in shift)
    off = _small(root, tmp_path / "off", "incremental", init=str(plain), step=2,
                 calibrate_il_teacher=False)
    assert load_checkpoint(off)[1]["pseudo_logit_shift"] is None
    # offsets reach the pseudo labels
    teacher, _ = load_checkpoint(m_o)
    scan = open_dataset(root, "train")[0]
    shift = torch.zeros(NUSCENES_SPLIT.num_old)
    plain_labels = pseudo_labels(teacher, scan, NUSCENES_SPLIT, 1, 0)
    shift[int(plain_labels[plain_labels >= 1][0]) - 1] = -100.0  # forbid one predicted class
    moved = pseudo_labels(teacher, scan, NUSCENES_SPLIT, 1, 0, logit_shift=shift)
    assert not np.array_equal(moved, plain_labels)
    with pytest.raises(ConfigError, match="syn-at-last-step"):
        TrainConfig(stage="open", data="d", out="o", init="m",
                    il=Incremental(syn_at_last_step=True))


def test_calibration_without_a_val_split_is_skipped_and_said(nus, monkeypatch, tmp_path,
                                                              capsys):
    root, _, m_o = nus
    teacher, _ = load_checkpoint(m_o)
    il_teacher, _ = load_checkpoint(_small(root, tmp_path / "s1", "incremental",
                                           init=str(m_o), step=1))
    data = open_dataset(root, "train")
    monkeypatch.setattr(teacher_mod, "open_val", lambda cfg: (None, "no split 'val'"))
    cfg = TrainConfig(stage="incremental", data=str(root), out="o", init=str(m_o))
    assert teacher_mod.pseudo_logit_shift(teacher, cfg, NUSCENES_SPLIT) is None
    # the default calibration of an IL teacher is skipped, and says so
    assert teacher_mod.pseudo_logit_shift(il_teacher, cfg, NUSCENES_SPLIT) is None
    assert "not calibrated" in capsys.readouterr().out
    # a step that would have calibrated records that it could not: a val split that
    # appears later makes it stale (its saved fingerprint None differs from the split's)
    s1 = str(tmp_path / "s1" / "model.pt")
    s2 = _small(root, tmp_path / "s2", "incremental", init=s1, step=2)
    saved = runs.saved_inputs(s2.parent)
    assert saved["data"]["val"] is None and saved["data"]["train"] == data.fingerprint()
    cfg2 = TrainConfig(stage="incremental", data=str(root), out=str(s2.parent),
                       world="nuscenes", epochs=1, max_scans=2, model=SMALL, init=s1,
                       il=Incremental(step=2))
    assert runs.differences(saved, cfg2) == [f"the val split of {root} changed"]


def _small(world, out, stage, **kw):
    return train(TrainConfig.from_dict(dict(stage=stage, data=str(world), out=str(out),
                                            world="nuscenes", epochs=1, max_scans=2,
                                            model=SMALL, **kw)))


@pytest.fixture(scope="module")
def nus(tmp_path_factory):
    from real_mini.data.generate import generate_world

    root = tmp_path_factory.mktemp("nus") / "w"
    generate_world("nuscenes", root, {"train": 2, "val": 1, "test": 1}, seed=1, progress=False)
    out = tmp_path_factory.mktemp("nus_runs")
    closed = _small(root, out / "closed", "closed")
    m_o = _small(root, out / "open", "open", init=str(closed), num_redundant=5)
    return root, out, m_o


def test_sequential_two_steps_promote_one_rc_each(nus):
    root, out, m_o = nus
    s1 = _small(root, out / "s1", "incremental", init=str(m_o), step=1)
    s2 = _small(root, out / "s2", "incremental", init=str(s1), step=2)
    m1, p1 = load_checkpoint(s1)
    m2, p2 = load_checkpoint(s2)
    assert m1.config.num_promoted == 1 and m2.config.num_promoted == 2
    assert {"coverage", "accuracy"} <= set(p1["pseudo_label_quality"])
    test = open_dataset(root, "test")
    r = il_metrics(m2, test, NUSCENES_SPLIT, 2)
    assert set(r["iou"]) == set(NUSCENES_SPLIT.old + NUSCENES_SPLIT.novel[:2])
    # step 2 must start from step 1: skipping or repeating a step is refused
    with pytest.raises(ConfigError, match="already knows 1"):
        _small(root, out / "bad", "incremental", init=str(s1), step=1)


def test_il_scores_of_per_scan_confusions_are_il_metrics_plus_intervals(nus):
    from real_mini.evaluation.evaluate import closed_confusion, il_scores
    from real_mini.evaluation.intervals import il_change

    root, _, m_o = nus
    model, _ = load_checkpoint(m_o)
    test = open_dataset(root, "test")
    per_scan = closed_confusion(model, test, NUSCENES_SPLIT, 2, per_scan=True)
    assert per_scan.shape[0] == len(test)
    assert (per_scan.sum(0) == closed_confusion(model, test, NUSCENES_SPLIT, 2)).all()
    scored = il_scores(per_scan, NUSCENES_SPLIT, intervals=True)
    old = list(range(1, 1 + NUSCENES_SPLIT.num_old))
    novel = list(range(1 + NUSCENES_SPLIT.num_old, per_scan.shape[-1]))
    plain = {"miou_old": 100 * miou(per_scan.sum(0), old),
             "miou_novel": 100 * miou(per_scan.sum(0), novel)}
    assert scored["miou_old"] == plain["miou_old"]
    assert np.isnan(plain["miou_novel"]) and np.isnan(scored["miou_novel"])
    assert "miou_novel" not in scored["interval"]  # no class scored: nothing to resample
    assert {k: v for k, v in scored.items() if k != "interval"}.keys() == \
        il_metrics(model, test, NUSCENES_SPLIT, 2).keys()
    lo, hi = scored["interval"]["miou_old"]
    assert lo - 0.01 <= plain["miou_old"] <= hi + 0.01  # the interval is rounded to 0.01
    assert il_change(per_scan, per_scan, NUSCENES_SPLIT)["interval"] == [0.0, 0.0]


def test_il_markdown_prints_test_intervals_and_tab5_changes_when_the_json_has_them():
    from real_mini.experiments.incremental import il_markdown

    def row(v, interval=True):
        r = {"miou": v, "miou_novel": v / 2, "miou_old": v + 1, "iou": {}}
        return {**r, "interval": {k: [x - 1, x + 2] for k, x in r.items() if k != "iou"}} \
            if interval else r

    table = {m: {"val": row(30.0, False), "test": row(40.0)} for m in ("closed", "upper", "real")}
    steps = [{"step": k, "val": row(30.0, False),
              "test": {**row(41.0), "change": {"miou": 1.04, "interval": [-0.5, 2.3]}}}
             for k in (1, 2, 3, 4)]
    md = il_markdown({"world": "nuscenes", "table": table, "pseudo_labels": {},
                      "share_of_upper": {"real": {"share": 57.2, "interval": [48.4, 66.0]}},
                      "sequential": steps}, NUSCENES_SPLIT)
    assert ("| REAL | 30.0 | 15.0 | 31.0 | 40.0 (39.0-42.0) | 20.0 (19.0-22.0) "
            "| 41.0 (40.0-43.0) |") in md
    assert "Test cells in brackets" in md
    assert "REAL_2 +1.0 (-0.5 to +2.3)" in md
    assert "share of the upper bound's" in md and "REAL 57.2 % (48.4-66.0 %)" in md
    assert "### Tab. 4: incremental learning, nuscenes world," in md
    # a data set's result (run_il copies run_oseg's scene) names its scans in both headings
    named = il_markdown({"world": "nuscenes", "scene": "mini scans", "table": table,
                         "pseudo_labels": {}, "sequential": steps}, NUSCENES_SPLIT)
    assert "world" not in named and "### Tab. 5: one novel class per step, mini scans" in named
    table["real"]["test"].pop("interval")  # a result without intervals
    md = il_markdown({"world": "nuscenes", "table": {"real": table["real"]},
                      "pseudo_labels": {}}, NUSCENES_SPLIT)
    assert "| REAL | 30.0 | 15.0 | 31.0 | 40.0 | 20.0 | 41.0 |" in md
    assert "brackets" not in md and "share" not in md


def test_first_step_keeps_m_o_weights_and_rc_layout(nus):
    root, out, m_o = nus
    teacher, _ = load_checkpoint(m_o)
    path = _small(root, out / "fe", "incremental", init=str(m_o), step=1, method="feature")
    model, _ = load_checkpoint(path)
    t, m = teacher.state_dict(), model.state_dict()
    # feature extraction: the backbone and normal classifiers are untouched ...
    for k in t:
        if "redundant" not in k:
            assert torch.equal(t[k], m[k]), k
    # ... and so are the RCs that still score the unknown; only RC 0 learned
    assert not torch.equal(t["head.redundant.weight"][0], m["head.redundant.weight"][0])
    assert torch.equal(t["head.redundant.weight"][1:], m["head.redundant.weight"][1:])


@pytest.mark.parametrize("method", ["finetune", "lwf"])
def test_baselines_train(nus, method):
    root, out, m_o = nus
    path = _small(root, out / method, "incremental", init=str(m_o), step=1, method=method)
    log = json.loads((path.parent / "train_log.jsonl").read_text().splitlines()[-1])
    assert np.isfinite(log["loss"])
    if method == "lwf":
        assert {"ce", "kd"} <= set(log)


def test_incremental_view_labels_only_the_new_class(nus):
    root, _, _ = nus
    scan = open_dataset(root, "train")[0]
    lab = model_labels(scan, NUSCENES_SPLIT, "incremental", step=2)
    assert set(np.unique(lab)) <= {IGNORE, NUSCENES_SPLIT.num_old + 2}
    both = model_labels(scan, NUSCENES_SPLIT, "incremental", step=2, known=0)
    assert set(np.unique(both)) <= {IGNORE, 13, 14}


def test_evaluate_cli_writes_il_metrics(nus, tmp_path, capsys):
    from real_mini.cli import main

    root, out, m_o = nus
    s1 = _small(root, out / "cli-s1", "incremental", init=str(m_o), step=1)
    assert main(["evaluate", "--data", str(root), "--world", "nuscenes", "--incremental",
                 str(s1), "--out", str(tmp_path)]) == 0
    row = json.loads((tmp_path / "il_metrics.json").read_text())["nuscenes"][str(s1)]
    assert row["step"] == 1 and row["method"] == "real"
    assert {"miou_old", "miou_novel", "miou"} <= set(row["test"])
    lo, hi = row["test"]["interval"]["miou_old"]
    assert lo <= row["test"]["miou_old"] + 0.01 and row["test"]["miou_old"] <= hi + 0.01
    assert "share_of_upper" not in row  # no upper bound among the checkpoints
    printed = capsys.readouterr().out
    assert (tmp_path / "il_table.md").read_text() in printed
    assert f"| {s1} | incremental, real | 1 | " in printed
    assert f"| {row['test']['miou_old']:.1f} ({lo:.1f}-{hi:.1f}) | –" in printed  # no share


def _bn_stats(model):
    return {k: v.clone() for k, v in model.state_dict().items() if "running" in k}


@pytest.mark.parametrize("freeze", [True, False])
def test_fine_tuning_keeps_the_init_batchnorm_statistics_unless_told(nus, tmp_path, freeze):
    root, out, m_o = nus
    teacher, _ = load_checkpoint(m_o)
    path = _small(root, tmp_path / "s1", "incremental", init=str(m_o), step=1,
                  freeze_bn=freeze)
    model, _ = load_checkpoint(path)
    before, after = _bn_stats(teacher), _bn_stats(model)
    assert before and before.keys() == after.keys()
    same = all(torch.equal(before[k], after[k]) for k in before)
    assert same == freeze
    # the weights learn either way
    assert not torch.equal(teacher.state_dict()["head.normal.weight"],
                           model.state_dict()["head.normal.weight"])


def test_cli_switches_reach_the_train_config(monkeypatch, tmp_path):
    from real_mini import cli
    from real_mini.training import trainer

    seen = {}

    def fake_train(cfg):
        seen["cfg"] = cfg
        return tmp_path / "o" / "model.pt"

    monkeypatch.setattr(trainer, "train", fake_train)
    cli.main(["train", "--stage", "incremental", "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--init", "m.pt", "--unknown-filter", "--no-freeze-bn"])
    cfg = seen["cfg"]
    assert cfg.il.pseudo_unknown_filter is True and cfg.freeze_bn is False
    assert cfg.syn.p_syn == 0.2 and cfg.il.syn_at_last_step is False
    assert cfg.il.calibrate_il_teacher is True
    cli.main(["train", "--stage", "incremental", "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--init", "m.pt", "--syn-at-last-step"])
    assert seen["cfg"].il.syn_at_last_step is True
    cli.main(["train", "--stage", "incremental", "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--init", "m.pt", "--no-calibrate-il-teacher"])
    assert seen["cfg"].il.calibrate_il_teacher is False
    for gone in ("--soft-pseudo", "--debias-pseudo", "--calibrate-pseudo"):  # rejected, deleted
        with pytest.raises(SystemExit):
            cli.main(["train", "--stage", "incremental", "--data", str(tmp_path), "--out",
                      str(tmp_path / "o"), "--init", "m.pt", gone])
    cli.main(["train", "--stage", "closed", "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--no-precise-bn"])
    assert seen["cfg"].precise_bn is False
    cli.main(["train", "--stage", "open", "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--init", "m.pt"])
    assert seen["cfg"].il.pseudo_unknown_filter is False and seen["cfg"].freeze_bn is True
    assert seen["cfg"].syn.p_syn == 0.5


def test_il_baselines_refuse_il_synthesis():
    with pytest.raises(ConfigError, match="syn-at-last-step"):
        TrainConfig(stage="incremental", data="d", out="o", init="m.pt",
                    il=Incremental(method="lwf", syn_at_last_step=True))


def test_precise_bn_recomputes_the_statistics_as_a_plain_average(nus, tmp_path):
    from real_mini.training.batchnorm import recompute_batchnorm_statistics

    root, out, _ = nus
    model, _ = load_checkpoint(out / "closed" / "model.pt")
    model.eval()
    data = open_dataset(root, "train")
    bn = next(m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    seen = []
    hook = bn.register_forward_hook(lambda m, inp, o: seen.append(inp[0].mean((0, 2, 3))))
    recompute_batchnorm_statistics(model, data, len(data))
    hook.remove()
    # one batch per scan, each weighing the same (momentum None = cumulative average)
    assert len(seen) == len(data)
    assert torch.allclose(bn.running_mean, torch.stack(seen).mean(0), atol=1e-5)
    assert bn.momentum == 0.1 and not model.training
    # in training it runs after the last epoch of closed / upper; the weights stay the same
    raw = _small(root, tmp_path / "raw", "closed", precise_bn=False)
    fine = _small(root, tmp_path / "fine", "closed")
    r, _ = load_checkpoint(raw)
    f, _ = load_checkpoint(fine)
    w = "head.normal.weight"
    assert torch.equal(r.state_dict()[w], f.state_dict()[w])
    assert not torch.equal(_bn_stats(r)["backbone.stem.0.1.running_mean"],
                           _bn_stats(f)["backbone.stem.0.1.running_mean"])


def test_il_synthesis_rescales_the_objects_of_k_syn(nus):
    from real_mini.training.trainer import make_sample

    root, _, _ = nus
    scans = open_dataset(root, "train")
    split = NUSCENES_SPLIT
    cfg = TrainConfig(stage="incremental", data=str(root), out="unused", world="nuscenes",
                      init="m.pt", syn=Synthesis(p_syn=1.0, min_points=1), augment=False)
    rescaled = set()
    for i in range(len(scans)):
        scan = scans[i]
        # every class labelled, as merged pseudo labels + new-class GT would be
        full = model_labels(scan, split, "upper")
        _, labels, syn = make_sample(scan, split, cfg, np.random.default_rng(0), full, known=0)
        assert (labels[syn] == UNKNOWN).all()
        rescaled |= set(np.unique(full[syn]).tolist())
    assert rescaled and rescaled <= set(split.model_ids(split.k_syn))


@pytest.mark.parametrize("keep", [False, True])
def test_il_synthesis_stops_at_the_step_that_leaves_no_class_unknown(nus, keep):
    from real_mini.training.trainer import make_sample

    root, _, _ = nus
    scans = open_dataset(root, "train")
    split = NUSCENES_SPLIT
    n = len(split.novel)
    counts = {}
    for step in (n - 1, n):
        cfg = TrainConfig(stage="incremental", data=str(root), out="unused", world="nuscenes",
                          init="m.pt", syn=Synthesis(p_syn=1.0, min_points=1), augment=False,
                          il=Incremental(step=step, syn_at_last_step=keep))
        counts[step] = sum(
            int(make_sample(scans[i], split, cfg, np.random.default_rng(0),
                            model_labels(scans[i], split, "upper"), known=step - 1)[2].sum())
            for i in range(len(scans)))
    assert counts[n - 1] > 0  # a novel class is still unknown: L_syn keeps M_i open-set
    assert (counts[n] > 0) == keep


def test_render_strip_writes_its_png_and_leaves_every_checkpoint_alone(nus, tmp_path):
    # regression: the strip once saved itself over the last step's model.pt
    from real_mini.errors import RenderError
    from real_mini.experiments.incremental import render_strip
    from real_mini.rendering.figures import save_png

    root, out, m_o = nus
    s1 = _small(root, tmp_path / "s1", "incremental", init=str(m_o), step=1)
    before = s1.read_bytes()
    oseg = {"data": str(root), "checkpoints": {"closed": str(out / "closed" / "model.pt"),
                                               "open-real": str(m_o)}}
    result = {"sequential": [{"step": 1, "checkpoint": str(s1)}]}
    png = render_strip(result, oseg, NUSCENES_SPLIT, open_dataset(root, "test"),
                       tmp_path / "strip.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert s1.read_bytes() == before
    with pytest.raises(RenderError, match=r"\.png"):
        save_png(np.zeros((2, 2, 3), np.uint8), s1)
    assert s1.read_bytes() == before


def test_reused_runs_must_come_from_the_same_data(nus, tmp_path):
    import shutil

    from real_mini.data.generate import generate_world
    from real_mini.experiments.oseg import train_or_reuse

    root, _, m_o = nus
    world = tmp_path / "w"
    shutil.copytree(root, world)

    def cfg(name, init, step):
        return TrainConfig(stage="incremental", data=str(world), out=str(tmp_path / name),
                           world="nuscenes", epochs=1, max_scans=2, model=SMALL,
                           init=str(init), il=Incremental(step=step))

    s1 = train_or_reuse(cfg("s1", m_o, 1))
    s2 = train_or_reuse(cfg("s2", s1, 2))  # its teacher is an IL model: offsets from val
    assert set(runs.saved_inputs(s1.parent)["data"]) == {"train"}
    assert set(runs.saved_inputs(s2.parent)["data"]) == {"train", "val"}
    # the same world generated with a larger val split: the train scans are the same ones
    generate_world("nuscenes", world, {"train": 2, "val": 2, "test": 1}, seed=1,
                   progress=False, force=True)
    stamp = s1.stat().st_mtime_ns
    assert train_or_reuse(cfg("s1", m_o, 1)) == s1 and s1.stat().st_mtime_ns == stamp
    with pytest.raises(ConfigError, match="val split .* changed"):
        train_or_reuse(cfg("s2", s1, 2))
    assert s2.exists()  # refused, not deleted
    # another seed changes the train scans: nothing trained on them is reused
    generate_world("nuscenes", world, {"train": 2, "val": 2, "test": 1}, seed=2,
                   progress=False, force=True)
    with pytest.raises(ConfigError, match="train split .* changed"):
        train_or_reuse(cfg("s1", m_o, 1))
    # a run killed and resumed on other data would mix two data sets: refused
    (s2.parent / "model.pt").unlink()
    with pytest.raises(ConfigError, match="val split .* changed"):
        train(cfg("s2", s1, 2).updated(resume=True))


def test_runs_on_discovered_labels_are_reused_only_with_the_same_labels(nus, tmp_path):
    """The loop rewrites its label file every round; a run trained on other labels
    must not pass for the new one, and one with the same labels must (the file's
    bytes change with the order and time it was written)."""
    import shutil

    from real_mini.data.labels import save_labels
    from real_mini.errors import ResumeMismatch
    from real_mini.experiments.oseg import train_or_reuse

    root, _, m_o = nus
    train_set = open_dataset(root, "train")
    labels = {name: np.full(len(train_set[i]), IGNORE) for i, name in
              enumerate(train_set.names())}
    assert len(labels) == 2
    first = next(iter(labels))
    labels[first][:50] = 1 + NUSCENES_SPLIT.num_old  # the class of step 1
    path = save_labels(tmp_path / "labels.npz", labels)
    cfg = TrainConfig(stage="incremental", data=str(root), out=str(tmp_path / "il"),
                      world="nuscenes", epochs=1, max_scans=2, model=SMALL, init=str(m_o),
                      il=Incremental(step=1, novel_labels=str(path)))
    run = train_or_reuse(cfg)
    stamp, before = run.stat().st_mtime_ns, path.read_bytes()
    save_labels(path, dict(reversed(labels.items())))  # other bytes, the same labels
    assert path.read_bytes() != before
    assert train_or_reuse(cfg) == run and run.stat().st_mtime_ns == stamp
    labels[first][50:60] = 1 + NUSCENES_SPLIT.num_old
    save_labels(path, labels)
    with pytest.raises(ConfigError, match="novel labels of .* changed"):
        train_or_reuse(cfg)
    assert run.exists()  # refused, not deleted
    # an interrupted run (last.pt only) on the old labels: --resume refuses, --force restarts
    shutil.copytree(run.parent, tmp_path / "cut")
    (tmp_path / "cut" / "model.pt").unlink()
    cut = dataclasses.replace(cfg, out=str(tmp_path / "cut"))
    with pytest.raises(ResumeMismatch, match="novel labels of .* changed"):
        train_or_reuse(cut)
    assert (tmp_path / "cut" / "last.pt").exists()
    fresh = train_or_reuse(cut, force=True)
    assert runs.saved_inputs(fresh.parent)["data"][runs.NOVEL_LABELS] == runs.labels_digest(path)


def test_the_loop_table_prints_each_rounds_paired_change_when_the_json_has_it():
    from real_mini.experiments.open_world import open_world_markdown

    def round_(k, change=None):
        test = {"miou_novel": 5.0 * k, "miou_old": 40.0, **({"change": change} if change else {})}
        return {"step": k, "found_objects": 3, "novel_objects": 9, "false_objects": 1,
                "labelled_share_of_new_class_points": 0.5, "threshold": 0.1, "test": test}

    rounds = [round_(1), round_(2, {"miou_novel": 5.0, "interval": [1.04, 9.0]})]
    md = open_world_markdown({"world": "nuscenes", "rounds": rounds, "all_labels": []},
                             NUSCENES_SPLIT)
    assert "round 2 +5.0 (+1.0 to +9.0)." in md and "round 1" not in md
    rounds[1]["test"].pop("change")  # a result without intervals
    assert "paired" not in open_world_markdown({"world": "nuscenes", "rounds": rounds,
                                                "all_labels": []}, NUSCENES_SPLIT)


def test_il_markdown_says_when_rows_average_different_old_classes():
    """A class without a test point enters the mean of the rows that predict it at IoU 0 and
    is left out of the others': the table says so and gives the means over shared classes."""
    from real_mini.experiments.incremental import il_markdown

    old = NUSCENES_SPLIT.old

    def row(absent):
        iou = {c: 50.0 for c in old} | {"other_flat": absent}
        return {"miou": 0.0, "miou_novel": 0.0, "miou_old": 0.0, "iou": iou}

    table = {"feature": {"val": row(None), "test": row(None)},
             "real": {"val": row(None), "test": row(0.0)}}
    md = il_markdown({"world": "nuscenes", "table": table, "pseudo_labels": {}},
                     NUSCENES_SPLIT)
    assert "other_flat: no test point. The rows that predict it (REAL) count it at IoU 0" in md
    assert f"over the {len(old) - 1} old classes every row scores: Feature extraction " \
           "50.0; REAL 50.0." in md
    table["feature"]["test"] = row(0.0)
    assert "no test point" not in il_markdown(
        {"world": "nuscenes", "table": table, "pseudo_labels": {}}, NUSCENES_SPLIT)
