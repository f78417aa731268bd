"""A tiny end-to-end run of both OSeg stages and the evaluation, through the CLI."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from real_mini.cli import main
from real_mini.data.dataset import model_labels, open_dataset
from real_mini.data.taxonomy import KITTI_SPLIT, UNKNOWN
from real_mini.training.trainer import Runtime, Synthesis, TrainConfig, make_sample, train

SMALL = {"widths": [8, 16], "feat_dim": 16}


@pytest.fixture(scope="module")
def runs(tiny_world, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    cfg = out / "small.json"
    cfg.write_text(json.dumps({"model": SMALL, "max_scans": 2}))
    common = ["--data", str(tiny_world), "--config", str(cfg), "--epochs", "1"]
    assert main(["train", "--stage", "closed", "--out", str(out / "closed"), *common]) == 0
    assert main(["train", "--stage", "open", "--out", str(out / "open"),
                 "--init", str(out / "closed" / "model.pt"), *common]) == 0
    return out


def test_stages_write_checkpoints_and_logs(runs):
    for stage in ("closed", "open"):
        log = (runs / stage / "train_log.jsonl").read_text().splitlines()
        assert len(log) == 1 and np.isfinite(json.loads(log[0])["loss"])
        assert (runs / stage / "model.pt").is_file() and (runs / stage / "last.pt").is_file()
    line = json.loads((runs / "open" / "train_log.jsonl").read_text())
    assert {"l_ori", "l_uk", "l_syn"} <= set(line)


def test_evaluate_writes_json_and_table(runs, tiny_world, capsys):
    out = runs / "eval"
    args = ["evaluate", "--data", str(tiny_world), "--closed", str(runs / "closed" / "model.pt"),
            "--open", str(runs / "open" / "model.pt"), "--out", str(out)]
    assert main(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())["kitti"]
    assert set(metrics) == {"closed", "msp", "maxlogit", "mcdropout", "real"}
    for row in metrics.values():
        assert {"aupr", "aupr_ap", "auroc", "fpr95", "miou_old", "miou_novel", "miou"} <= set(row)
        # the same metrics on val, at the λ_th picked there: where choices are made
        assert row["val"]["threshold"] == row["threshold"]
        assert {"aupr", "auroc", "miou_old"} <= set(row["val"])
    # scored on the val scans, not a copy of the test row
    assert any(r["val"]["miou_old"] != r["miou_old"] for r in metrics.values())
    assert "| REAL |" in (out / "table1.md").read_text()
    # Tab. 1's intervals: the tiny world's test scans hold novel points
    intervals = json.loads((out / "intervals.json").read_text())["kitti"]
    assert set(intervals["rows"]) == {"msp", "maxlogit", "mcdropout", "real"}
    vs = intervals["real_vs_best"]
    assert vs["aupr_ratio"] == pytest.approx(metrics["real"]["aupr"] / max(
        metrics[m]["aupr"] for m in ("msp", "maxlogit", "mcdropout")), abs=1e-3)
    assert set(intervals["miou_old"]) == {"closed", "real"}
    assert intervals["real_vs_closed"]["miou_old_change"] == pytest.approx(
        metrics["real"]["miou_old"] - metrics["closed"]["miou_old"], abs=0.01)
    table = (out / "table1.md").read_text()
    assert "REAL against the best baseline" in table and "REAL minus M_c" in table
    # results are never overwritten silently
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err


def test_evaluate_incremental_gives_each_il_model_its_share_of_the_upper_bound(runs, tiny_world,
                                                                           capsys):
    from real_mini.data.taxonomy import get_split
    from real_mini.evaluation.evaluate import closed_confusion
    from real_mini.evaluation.intervals import il_share
    from real_mini.model.network import load_checkpoint

    common = ["--data", str(tiny_world), "--config", str(runs / "small.json"), "--epochs", "1"]
    assert main(["train", "--stage", "upper", "--out", str(runs / "upper"), *common]) == 0
    assert main(["train", "--stage", "incremental", "--out", str(runs / "il"), "--init",
                 str(runs / "open" / "model.pt"), "--step", "1", *common]) == 0
    il, upper, out = runs / "il" / "model.pt", runs / "upper" / "model.pt", runs / "il-eval"
    args = ["evaluate", "--data", str(tiny_world), "--closed", str(runs / "closed" / "model.pt"),
            "--incremental", str(il), "--upper", str(upper), "--out", str(out)]
    assert main(args) == 0
    rows = json.loads((out / "il_metrics.json").read_text())["kitti"]
    assert [r["stage"] for r in rows.values()] == ["closed", "incremental", "upper"]
    test = open_dataset(tiny_world, "test")
    split = get_split("kitti")
    per_scan = [closed_confusion(load_checkpoint(p)[0], test, split, 1, per_scan=True)
                for p in (upper, il)]
    assert rows[str(il)]["share_of_upper"] == il_share(*per_scan, split)
    assert "share_of_upper" not in rows[str(upper)]  # nor in M_c's, which knows no novel class
    closed = rows[str(runs / "closed" / "model.pt")]
    assert "share_of_upper" not in closed
    # every row over the same classes, as Tab. 3: M_c knows no novel class, so its novel
    # mIoU is 0 and its mIoU averages that 0 in, as run_il scores it
    assert {r["scored_at"] for r in rows.values()} == {1} and closed["step"] == 0
    from real_mini.evaluation.report import evaluate_il

    alone = evaluate_il(str(tiny_world), "kitti", str(out / "mc"),
                        [str(runs / "closed" / "model.pt")])["kitti"]
    assert list(alone.values())[0]["test"] == closed["test"]  # alone as beside IL models
    assert closed["test"]["miou_novel"] == 0.0
    assert closed["test"]["miou"] < closed["test"]["miou_old"]
    assert (out / "il_table.md").read_text() in capsys.readouterr().out
    assert "over all the classes, the novel ones included" in (out / "il_table.md").read_text()
    # --open belongs to Tab. 1, not to the IL table: refused, not ignored
    assert main([*args[:-2], "--open", str(runs / "open" / "model.pt"), "--out",
                 str(out / "x")]) == 2
    assert "--open scores Tab. 1" in capsys.readouterr().err
    assert not (out / "x").exists()


def test_mc_dropout_scores_are_reproducible_and_leave_the_global_rng_alone(runs, tiny_world):
    import torch

    from real_mini.evaluation.evaluate import predict_scan
    from real_mini.model.network import load_checkpoint

    model, _ = load_checkpoint(runs / "closed" / "model.pt")
    scan = open_dataset(tiny_world, "test")[0]
    torch.manual_seed(123)
    state = torch.get_rng_state()
    a = predict_scan(model, scan, "mcdropout", KITTI_SPLIT.num_old)["score"]
    assert torch.equal(torch.get_rng_state(), state)
    b = predict_scan(model, scan, "mcdropout", KITTI_SPLIT.num_old)["score"]
    np.testing.assert_array_equal(a, b)
    assert a.std() > 0  # dropout really sampled different masks across the points


def _closed(world, out, epochs, resume=False, keep_epochs=False):
    return train(TrainConfig(stage="closed", data=str(world), out=str(out), epochs=epochs,
                             max_scans=2, model=SMALL,
                             runtime=Runtime(resume=resume, keep_epochs=keep_epochs)))


def test_same_seed_same_numbers_and_resume_matches(tiny_world, tmp_path):
    import torch

    from real_mini.model.network import read_checkpoint

    a = read_checkpoint(_closed(tiny_world, tmp_path / "a", 2, keep_epochs=True))["state_dict"]
    b = read_checkpoint(_closed(tiny_world, tmp_path / "b", 2))["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a run keeps last.pt and model.pt; epoch_NN.pt only when asked (Runtime.keep_epochs)
    assert sorted(p.name for p in (tmp_path / "a").glob("*.pt")) == [
        "epoch_01.pt", "epoch_02.pt", "last.pt", "model.pt"]
    assert sorted(p.name for p in (tmp_path / "b").glob("*.pt")) == ["last.pt", "model.pt"]
    # stop after epoch 1, then resume to epoch 2: the same weights as the uninterrupted run
    import shutil

    (tmp_path / "c").mkdir()
    shutil.copy(tmp_path / "a" / "epoch_01.pt", tmp_path / "c" / "last.pt")
    c = read_checkpoint(_closed(tiny_world, tmp_path / "c", 2, resume=True))["state_dict"]
    assert all(torch.equal(a[k], c[k]) for k in a)


def test_open_stage_sees_synthesized_unknowns_and_no_novel_labels(tiny_world):
    data = open_dataset(tiny_world, "train")
    cfg = TrainConfig(stage="open", data=str(tiny_world), out="unused", init="unused",
                      syn=Synthesis(p_syn=1.0), augment=False)
    rng = np.random.default_rng(0)
    seen_syn = False
    for i in range(len(data)):
        _, labels, syn = make_sample(data[i], KITTI_SPLIT, cfg, rng)
        ov = model_labels(data[i], KITTI_SPLIT, "eval") == UNKNOWN
        assert np.all(labels[ov] == -1)  # novel labels are void in training
        assert np.all(labels[syn] == UNKNOWN)
        seen_syn |= bool(syn.any())
    assert seen_syn


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["train", "--stage", "open", "--data", str(tmp_path), "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("real-mini: error:") and "--init" in err and "Traceback" not in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"learning_rate": 1}))
    assert main(["train", "--stage", "closed", "--data", str(tmp_path), "--out",
                 str(tmp_path / "o"), "--config", str(bad)]) == 2
    assert "unknown keys ['learning_rate']" in capsys.readouterr().err


def test_finished_runs_are_reused_and_never_silently_replaced(tiny_world, tmp_path):
    from real_mini.errors import ConfigError
    from real_mini.experiments.oseg import train_or_reuse

    cfg = TrainConfig(stage="closed", data=str(tiny_world), out=str(tmp_path / "r"), epochs=1,
                      max_scans=1, model=SMALL)
    path = train_or_reuse(cfg)
    stamp = path.stat().st_mtime_ns
    assert train_or_reuse(cfg) == path and path.stat().st_mtime_ns == stamp
    other = cfg.updated(lr=0.5)
    with pytest.raises(ConfigError, match=r"other inputs \(lr: None -> 0.5\)"):
        train_or_reuse(other)
    assert path.stat().st_mtime_ns == stamp
    # where and how fast it trains is not what it learns: same key
    assert train_or_reuse(cfg.updated(threads=1)) == path
    assert path.stat().st_mtime_ns == stamp


def test_run_key_names_every_input_that_changed(tiny_world, tmp_path):
    """Same inputs reuse; a changed config, init checkpoint or data split is named."""
    from real_mini.errors import ConfigError
    from real_mini.experiments.oseg import train_or_reuse
    from real_mini.model.network import load_checkpoint
    from real_mini.training import runs

    closed = train_or_reuse(TrainConfig(stage="closed", data=str(tiny_world),
                                        out=str(tmp_path / "c"), epochs=1, max_scans=1,
                                        model=SMALL))
    opened = TrainConfig(stage="open", data=str(tiny_world), out=str(tmp_path / "o"),
                         init=str(closed), epochs=1, max_scans=1)
    m_o = train_or_reuse(opened)
    saved = runs.saved_inputs(m_o.parent)
    assert runs.differences(saved, opened) == []
    assert saved == load_checkpoint(m_o)[1]["run_inputs"]
    assert len(runs.run_key(saved)) == 16 and runs.run_key(saved) == runs.run_key(dict(saved))
    # the init checkpoint: its bytes, not its time stamp
    import os

    os.utime(closed, (1, 1))
    assert runs.differences(saved, opened) == []
    original = closed.read_bytes()
    closed.write_bytes(original + b"\0")
    assert runs.differences(saved, opened) == [f"the --init checkpoint {closed} changed"]
    with pytest.raises(ConfigError, match="--init checkpoint"):
        train_or_reuse(opened)
    closed.write_bytes(original)
    # a config field, and a split it read
    assert runs.differences(saved, opened.updated(lambda_syn=2.0)) == [
        "lambda_syn: 1.0 -> 2.0"]
    # a run saved when the RCs' rate was head_lr_scale (and g_nm's too): the same at x1
    legacy = {**saved, "config": {k: v for k, v in saved["config"].items() if k != "rc_lr_scale"}}
    assert runs.differences({**legacy, "config": {**legacy["config"], "head_lr_scale": 1.0}},
                            opened) == []
    assert runs.differences({**legacy, "config": {**legacy["config"], "head_lr_scale": 30.0}},
                            opened) == ["rc_lr_scale: '30.0 for the whole head (head_lr_scale)' "
                                        "-> 1.0"]
    with pytest.raises(ConfigError, match="now 'rc_lr_scale'"):
        TrainConfig.from_dict({"stage": "open", "data": "d", "out": "o", "head_lr_scale": 1.0})
    elsewhere = opened.updated(data=str(tmp_path / "gone"))
    assert f"the train split of {tmp_path / 'gone'} changed" in runs.differences(saved,
                                                                                elsewhere)
    # a run with no saved inputs (an older real-mini) is never the same run
    (m_o.parent / runs.RUN_INPUTS).unlink()
    assert runs.differences(runs.saved_inputs(m_o.parent), opened) == []  # model.pt has them
    assert runs.differences(None, opened) == ["it has no run key (written by an older "
                                              "real-mini)"]


def test_resume_with_another_config_is_refused_naming_the_field(tiny_world, tmp_path):
    import shutil

    from real_mini.errors import ConfigError

    _closed(tiny_world, tmp_path / "a", 1, keep_epochs=True)
    (tmp_path / "c").mkdir()
    shutil.copy(tmp_path / "a" / "epoch_01.pt", tmp_path / "c" / "last.pt")
    # 1 -> 3 epochs would restore a cosine schedule that already ended at epoch 1
    with pytest.raises(ConfigError, match=r"other inputs \(epochs: 1 -> 3"):
        _closed(tiny_world, tmp_path / "c", 3, resume=True)


def test_lovasz_weight_must_not_be_negative():
    from real_mini.errors import ConfigError

    with pytest.raises(ConfigError, match=">= 0"):
        TrainConfig(stage="closed", data="d", out="o", lovasz=-1.0)


def test_point_fraction_must_be_a_share():
    from real_mini.errors import ConfigError

    for bad in (0.0, 1.5):
        with pytest.raises(ConfigError, match="point_fraction"):
            TrainConfig(stage="closed", data="d", out="o", point_fraction=bad)


def test_rc_rate_scale_must_be_positive_and_reaches_only_the_redundancy_classifiers(
        tiny_world, tmp_path):
    import torch

    from real_mini.errors import ConfigError
    from real_mini.model.network import ModelConfig, RealNet
    from real_mini.training.trainer import optimizer_groups

    with pytest.raises(ConfigError, match="rc_lr_scale"):
        TrainConfig(stage="closed", data="d", out="o", rc_lr_scale=0.0)
    model = RealNet(ModelConfig(num_classes=5, num_redundant=3, **SMALL))
    base, rcs = optimizer_groups(model, list(model.parameters()), 1e-3, 30.0)
    assert rcs["lr"] == pytest.approx(3e-2) and base["lr"] == pytest.approx(1e-3)
    assert {id(p) for p in rcs["params"]} == {id(p) for p in model.head.redundant.parameters()}
    assert {id(p) for p in model.head.normal.parameters()} <= {id(p) for p in base["params"]}
    assert len(base["params"]) + len(rcs["params"]) == len(list(model.parameters()))
    # a run saves the two groups' rates with its optimizer
    out = tmp_path / "c"
    train(TrainConfig(stage="closed", data=str(tiny_world), out=str(out), epochs=1,
                      max_scans=1, model=SMALL, rc_lr_scale=5.0, lr=1e-3))
    groups = torch.load(out / "last.pt", weights_only=True)["optimizer"]["param_groups"]
    assert [g["initial_lr"] for g in groups] == [pytest.approx(1e-3), pytest.approx(5e-3)]


def test_schedule_warms_up_then_decays_to_zero():
    from real_mini.training.trainer import warmup_cosine

    f = warmup_cosine(100)
    factors = [f(t) for t in range(100)]
    assert factors[0] == pytest.approx(0.1) and factors[9] == pytest.approx(1.0)
    assert all(a <= b for a, b in zip(factors[:10], factors[1:10], strict=False))
    assert all(a >= b for a, b in zip(factors[10:], factors[11:], strict=False))
    assert factors[-1] < 0.01


def test_point_sample_is_a_seeded_sorted_share():
    from real_mini.training.trainer import point_sample

    assert point_sample(1000, 1.0, np.random.default_rng(0)) is None
    a = point_sample(1000, 0.25, np.random.default_rng(0))
    b = point_sample(1000, 0.25, np.random.default_rng(0))
    assert len(a) == 250 and len(set(a.tolist())) == 250 and bool((a[1:] > a[:-1]).all())
    assert a.equal(b)


def test_table1_marks_metrics_that_are_undefined_without_novel_points():
    from real_mini.evaluation.evaluate import table1_markdown

    nan = float("nan")
    row = {"aupr": nan, "aupr_ap": nan, "auroc": nan, "fpr95": nan, "miou_old": 7.25}
    table = table1_markdown({"kitti": {"real": row}})
    assert "| REAL | – | – | – | – | 7.2 |" in table and "nan" not in table
    assert "undefined" in table and "the test split has no point" in table
    assert "the val split has no point" in table1_markdown({"kitti": {"real": row}}, "val")
    full = {"aupr": 10.0, "aupr_ap": 10.0, "auroc": 90.0, "fpr95": 20.0, "miou_old": 40.0}
    assert "undefined" not in table1_markdown({"kitti": {"real": full}})


def test_the_closed_set_row_prints_no_open_set_metric():
    """M_c has no unknown score: its JSON holds the paper's 0 / 100, which a reader takes
    for a perfectly inverted ranking, so the tables print – (Tab. 1 and Tab. 2's row 1)."""
    from real_mini.evaluation.evaluate import table1_markdown
    from real_mini.experiments.oseg_tables import ablation_markdown

    closed = {"aupr": 0.0, "aupr_ap": 0.0, "auroc": 0.0, "fpr95": 100.0, "miou_old": 60.0,
              "val": {"aupr": 0.0, "auroc": 0.0, "miou_old": 61.0}}
    real = {"aupr": 10.0, "aupr_ap": 9.0, "auroc": 90.0, "fpr95": 20.0, "miou_old": 59.0,
            "val": {"aupr": 11.0, "auroc": 91.0, "miou_old": 60.0}}
    table = table1_markdown({"kitti": {"closed": closed, "real": real}})
    assert "| Closed-set | – | – | – | – | 60.0 |" in table
    assert "| REAL | 10.0 | 9.0 | 90.0 | 20.0 | 59.0 |" in table
    assert "undefined" not in table  # that note is for a split without novel points
    tab2 = ablation_markdown({"world": "kitti", "table1": {"closed": closed},
                              "variants": {"lcal_only": real, "real": real}})
    assert "| 1 | ✗ | ✗ | – | – | 60.0 | – | – | 61.0 |" in tab2
    assert "| 2 | ✓ | ✗ | 10.0 | 90.0 | 59.0 | 11.0 | 91.0 | 60.0 |" in tab2

def test_ablation_tables_show_val_next_to_test_and_mark_missing_val():
    from real_mini.experiments.oseg_tables import oseg_markdown

    def row(x, val=True):
        r = {"aupr": x, "aupr_ap": x, "auroc": x, "fpr95": x, "miou_old": x, "miou_novel": x,
             "miou": x, "threshold": 0.5}
        return {**r, "val": {**r, "aupr": x + 1, "auroc": x + 2, "miou_old": x + 3}} if val else r

    variants = {"real": row(10.0), "lcal_only": row(2.0), "ground": row(20.0, val=False),
                "lambda_cal=0.5": row(30.0)}
    result = {"world": "kitti", "variants": variants, "timings_s": {},
              "table1": {m: row(5.0) for m in ("closed", "msp", "maxlogit", "mcdropout", "real",
                                               "upper")}}
    md = oseg_markdown(result)
    assert ("| Row | L_cal | L_syn | AUPR | AUROC | mIoU_old | val AUPR | val AUROC | "
            "val mIoU_old |") in md
    assert "| plain (paper) | 10.0 | 10.0 | 10.0 | 11.0 | 12.0 | 13.0 |" in md
    assert "| ground-aware | 20.0 | 20.0 | 20.0 | – | – | – |" in md
    assert "| lambda_cal | 0.5 | 30.0 | 30.0 | 30.0 | 31.0 | 32.0 | 33.0 |" in md
    # a data set's result names its scans and split in every heading, a world's by default
    assert "kitti world (test split)" in md and "### Fig. 6: sweeps, kitti world" in md
    named = oseg_markdown({**result, "scene": "mini scans", "split_name": "val"})
    assert "world" not in named and "test" not in named.lower()
    assert named == oseg_markdown(result, split_name="val", scene="mini scans")
    assert "### Tab. 1: open-set semantic segmentation, mini scans (val split)" in named
    assert "### Tab. 2: ablation of L_cal and L_syn, mini scans" in named


def test_per_class_table_scores_each_old_class_and_names_the_ones_below_the_goal():
    from real_mini.data.taxonomy import IGNORE, KITTI_SPLIT, UNKNOWN
    from real_mini.evaluation.evaluate import Collected, per_class_report
    from real_mini.experiments.oseg_tables import oseg_markdown

    car, road, truck = (KITTI_SPLIT.model_classes.index(c) for c in ("car", "road", "truck"))
    target = np.array([car] * 4 + [road] * 995 + [truck] * 1 + [UNKNOWN] * 3 + [IGNORE] * 2)
    pred = np.array([car, car, car, road] + [road] * 995 + [car] + [car] * 3 + [road] * 2)
    c = Collected(target=target, pred=pred, score=np.zeros(len(target)))
    per = per_class_report({"closed": c, "real": c}, KITTI_SPLIT)
    assert set(per) == {"closed", "real"}  # no upper bound collected: no column for it
    assert set(per["closed"]) == {"car", "road", "truck"}  # novel and void points left out
    assert per["closed"]["car"]["iou"] == pytest.approx(100 * 3 / 5, abs=0.05)  # 3 / (4 + 1)
    assert per["closed"]["truck"]["confused_with"] == [["car", 100.0]]
    closed_row = {"aupr": 0.0, "aupr_ap": 0.0, "auroc": 0.0, "fpr95": 100.0, "miou_old": 1.0}
    md = oseg_markdown({"world": "kitti", "variants": {}, "timings_s": {}, "per_class": per,
                        "table1": {"closed": closed_row}})
    assert "| car | 0.40 % | 60.0 | 60.0 | road 25 % |" in md
    # truck holds 0.1 % of the points at IoU 0, car 0.4 % at 60: only truck misses the goal
    assert "below IoU 40 for M_c: truck." in md


def _sweep_row(x: float, val_aupr_offset: float = 0.0) -> dict:
    """A result row of one M_o run, every metric derived from ``x`` (AUROC ``x + 50``)."""
    r = {"aupr": x, "aupr_ap": x, "auroc": x + 50, "fpr95": x, "miou_old": x,
         "miou_novel": x, "miou": x, "threshold": 0.5}
    return {**r, "val": {**r, "aupr": x + val_aupr_offset}}


def test_sweep_points_spread_over_seeds_in_the_table_and_figure():
    from real_mini.experiments.oseg_tables import oseg_markdown
    from real_mini.rendering.plots import sweep_plot

    row = _sweep_row
    variants = {"real": row(10.0), "lambda_cal=0.1": row(10.0), "lambda_cal=0.5": row(30.0)}
    seeds = {"real": {"1": row(12.0)}, "lambda_cal=0.1": {"1": row(12.0)},
             "lambda_cal=0.5": {"1": row(34.0)}}
    result = {"world": "kitti", "variants": variants, "variant_seeds": seeds, "timings_s": {},
              "table1": {m: row(5.0) for m in ("closed", "msp", "maxlogit", "real")}}
    md = oseg_markdown(result)
    assert "test AUPR, 2 seeds | test AUROC, seeds |" in md
    # REAL's own row of Tab. 1, over its seeds
    assert "REAL over training seeds 0, 1 (" in md
    assert "AUPR 11.0 (10.0-12.0), AUROC 61.0 (60.0-62.0), FPR95 11.0 (10.0-12.0)" in md
    assert "| lambda_cal | 0.5 | 30.0 | 80.0 | 30.0 | 30.0 | 80.0 | 30.0 | 32.0 (30.0-34.0) | " \
           "82.0 (80.0-84.0) |" in md
    points = {"lambda_cal": [(float(k.split("=")[1]), [v, *seeds[k].values()])
                             for k, v in variants.items() if "=" in k]}
    fig = sweep_plot(points)
    assert "2 training seeds" in fig.texts[0].get_text()
    assert all(ax.containers for ax in fig.axes)  # a range bar per split and metric
    lines = fig.axes[0].get_lines()
    assert list(lines[0].get_ydata()) == [11.0, 32.0]  # the mean over seeds, test
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["0.1", "0.5"]
    marked = sweep_plot(points, {"lambda_cal": 0.1})  # the recipe's value, marked
    assert [t.get_text() for t in marked.axes[0].get_xticklabels()] == ["0.1\n(recipe)", "0.5"]
    assert len(marked.axes[0].get_lines()) == len(lines) + 1  # and a line through it
    del result["variant_seeds"]  # results of one seed: no spread columns, one point each
    assert "seed" not in oseg_markdown(result)
    one = sweep_plot({"lambda_cal": [(0.5, [row(30.0)])]})
    assert "one seed per point" in one.texts[0].get_text() and not one.axes[0].containers


def test_the_recipes_seeds_shade_its_noise_across_every_sweep_panel():
    """Full-protocol results seed the recipe only: one seed per sweep point, the recipe's
    range shaded in each panel and printed in the table; the other points say "one seed"."""
    from real_mini.experiments.oseg_tables import oseg_markdown
    from real_mini.rendering.plots import sweep_plot

    def row(x):
        return _sweep_row(x, val_aupr_offset=1.0)  # val's band apart from test's

    variants = {"real": row(10.0), "lambda_cal=0.1": row(10.0), "lambda_cal=0.5": row(30.0)}
    seeds = {"real": {"1": row(12.0), "2": row(8.0)}, "lambda_cal=0.1": {"1": row(12.0),
                                                                        "2": row(8.0)}}
    result = {"world": "kitti", "variants": variants, "variant_seeds": seeds, "timings_s": {},
              "table1": {m: row(5.0) for m in ("closed", "msp", "maxlogit", "real")}}
    md = oseg_markdown(result)
    assert "| lambda_cal | 0.1 |" in md and "10.0 (8.0-12.0) | 60.0 (58.0-62.0) |" in md
    assert "| one seed | one seed |" in md
    points = {"lambda_cal": [(0.1, [variants["real"], *seeds["real"].values()]),
                             (0.5, [variants["lambda_cal=0.5"]])]}
    fig = sweep_plot(points, {"lambda_cal": 0.1})
    assert "shaded: the recipe's range over 3 training seeds" in fig.texts[0].get_text()
    aupr = fig.axes[0]
    bands = sorted(tuple(np.round(p.get_extents().transformed(aupr.transData.inverted())
                                  .intervaly, 6)) for p in aupr.patches)
    assert bands == [(8.0, 12.0), (9.0, 13.0)]  # test, val: the recipe's lowest to highest
    assert len(aupr.containers) == 2  # a range bar at the recipe only, per split
    assert "one seed per point" in sweep_plot(points).texts[0].get_text()  # no recipe, no band



class Stop(Exception):
    """Raised where a protocol's evaluation would start: its training configs are all a test
    of what it trains needs."""


def stop(*a, **k):
    raise Stop


@pytest.fixture
def recorder(tmp_path):
    """A stand-in for ``train_or_reuse`` that records each config (``recorder.seen``) and
    returns a checkpoint path without training."""
    seen: list[TrainConfig] = []

    def record(cfg, force=False):
        seen.append(cfg)
        return tmp_path / cfg.stage / "model.pt"

    record.seen = seen
    return record


def test_a_protocol_with_recipe_seeds_trains_the_recipe_again(tiny_world, tmp_path, monkeypatch,
                                                              recorder):
    from real_mini.experiments import oseg

    seen, record = recorder.seen, recorder
    proto = oseg.Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, ablations=False,
                          sweeps={"lambda_cal": [0.5]}, recipe_seeds=(1, 2))
    monkeypatch.setitem(oseg.PROTOCOLS, "probe", proto)
    monkeypatch.setattr(oseg, "train_or_reuse", record)
    monkeypatch.setattr(oseg, "open_dataset", stop)
    with pytest.raises(Stop):
        oseg.run_oseg("kitti", tmp_path, mode="probe", data=str(tiny_world), log=lambda *a: 0)
    opens = {Path(c.out).name: c for c in seen if c.stage == "open"}
    assert sorted(opens) == ["open-lambda_cal-0.5", "open-real", "open-real-seed1",
                             "open-real-seed2"]
    assert opens["open-real-seed2"].seed == 2 and opens["open-real"].seed == proto.seed
    assert opens["open-real-seed1"].updated(seed=proto.seed, out=opens["open-real"].out) \
        == opens["open-real"]  # only the seed differs


def test_recipe_seeds_train_without_sweeps_too(tiny_world, tmp_path, monkeypatch, recorder):
    """A protocol without sweeps (``REAL_PROTOCOL``, the real scans) still seeds the recipe:
    REAL's spread beside Tab. 1."""
    from real_mini.experiments import oseg

    proto = oseg.Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, ablations=False,
                          recipe_seeds=(3,))
    monkeypatch.setattr(oseg, "train_or_reuse", recorder)
    monkeypatch.setattr(oseg, "open_dataset", stop)
    with pytest.raises(Stop):
        oseg.run_oseg("kitti", tmp_path, data=str(tiny_world), protocol=proto,
                      log=lambda *a: 0)
    opens = sorted(Path(c.out).name for c in recorder.seen if c.stage == "open")
    assert opens == ["open-real", "open-real-seed3"]
    # the full protocol keeps the nuScenes world's results of one seed
    assert oseg.PROTOCOLS["full"].for_world("nuscenes").recipe_seeds == ()


def test_a_protocol_trains_each_world_with_its_own_epochs(tiny_world, tmp_path, monkeypatch,
                                                          recorder):
    """Protocol.per_world overrides the fields of one world only (the quick protocol trains
    the nuScenes world's M_c, upper bound and M_o longer than the KITTI world's)."""
    from real_mini.experiments import oseg

    seen, record = recorder.seen, recorder
    proto = oseg.Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, ablations=False,
                          per_world={"kitti": {"closed_epochs": 2, "open_epochs": 3},
                                     "nuscenes": {"upper_epochs": 5}})
    monkeypatch.setitem(oseg.PROTOCOLS, "probe", proto)
    monkeypatch.setattr(oseg, "train_or_reuse", record)
    monkeypatch.setattr(oseg, "open_dataset", stop)
    with pytest.raises(Stop):
        oseg.run_oseg("kitti", tmp_path, mode="probe", data=str(tiny_world), log=lambda *a: 0)
    assert {c.stage: c.epochs for c in seen} == {"closed": 2, "upper": 1, "open": 3}
    assert proto.closed_epochs == 1 and proto.for_world("kitti").closed_epochs == 2
    # a field replaced after for_world is not overridden again by the stage's own for_world
    mine = dataclasses.replace(proto.for_world("kitti"), closed_epochs=7)
    assert mine.for_world("kitti").closed_epochs == 7 and mine.for_world("kitti").per_world == {}
    quick = oseg.PROTOCOLS["quick"]
    assert quick.for_world("kitti").closed_epochs == quick.closed_epochs
    assert quick.for_world("nuscenes").closed_epochs > quick.closed_epochs
    with pytest.raises(TypeError):  # a misspelt field fails loudly instead of doing nothing
        oseg.Protocol({}, 1, 1, 1, per_world={"kitti": {"closed_epoch": 2}}).for_world("kitti")


def test_reals_il_steps_weigh_l_syn_by_the_protocols_il_lambda_syn(tiny_world, tmp_path,
                                                                   monkeypatch, recorder):
    """Protocol.il_lambda_syn reaches REAL's IL runs and the loop's rounds, not the baselines'
    (which synthesize nothing) nor M_o's."""
    from real_mini.experiments import incremental, oseg

    seen, record = recorder.seen, recorder
    proto = oseg.Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, ablations=False,
                          il_lambda_syn=0.3)
    monkeypatch.setitem(oseg.PROTOCOLS, "probe", proto)
    monkeypatch.setattr(incremental, "train_or_reuse", record)
    monkeypatch.setattr(incremental, "open_dataset", stop)
    ck = {"closed": "c.pt", "upper": "u.pt", "open-real": "o.pt"}
    with pytest.raises(Stop):
        incremental.run_il({"world": "kitti", "data": str(tiny_world), "checkpoints": ck},
                           tmp_path, mode="probe")
    weights = {c.il.method: c.syn.lambda_syn for c in seen}
    assert weights == {"finetune": 1.0, "feature": 1.0, "lwf": 1.0, "real": 0.3}
    assert oseg.PROTOCOLS["full"].il_lambda_syn == 1.0  # the paper's, until measured there


def test_every_stage_of_a_protocol_trains_with_its_lovasz_weight(tiny_world, tmp_path,
                                                                  monkeypatch):
    """One closed-set loss per protocol: M_o and M_i are fine-tuned with the Lovász term
    M_c learned with (without it, 4 epochs undid M_c's small classes)."""
    from real_mini.experiments import incremental, open_world, oseg

    class Stop(Exception):
        pass

    seen: list[TrainConfig] = []

    def record(cfg, force=False):
        seen.append(cfg)
        if cfg.stage in ("open", "incremental"):
            raise Stop  # the first fine-tuning run is all this test needs
        return tmp_path / cfg.stage / "model.pt"

    proto = oseg.Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, lovasz=0.5,
                          il_lambda_syn=0.4)
    monkeypatch.setitem(oseg.PROTOCOLS, "probe", proto)
    monkeypatch.setattr(oseg, "train_or_reuse", record)
    monkeypatch.setattr(incremental, "train_or_reuse", record)
    with pytest.raises(Stop):
        oseg.run_oseg("kitti", tmp_path, mode="probe", data=str(tiny_world), log=lambda *a: 0)
    ck = {"closed": "c.pt", "upper": "u.pt", "open-real": "o.pt"}
    with pytest.raises(Stop):
        incremental.run_il({"world": "kitti", "data": str(tiny_world), "checkpoints": ck},
                           tmp_path, mode="probe")
    # the open-world loop, with discovery stubbed out: only its config is looked at
    monkeypatch.setattr(open_world, "train_or_reuse", record)
    monkeypatch.setattr(open_world, "load_checkpoint", lambda *a, **k: (None, None))
    monkeypatch.setattr(open_world, "pick_model_threshold", lambda *a, **k: 0.5)
    monkeypatch.setattr(open_world, "discovery_round", lambda *a, **k: ({}, {}))
    monkeypatch.setattr(open_world, "save_labels", lambda path, labels: path)
    with pytest.raises(Stop):
        open_world.run_open_world({"world": "kitti", "data": str(tiny_world),
                                   "checkpoints": ck}, {}, tmp_path, mode="probe")
    assert [c.stage for c in seen] == ["closed", "upper", "open", "incremental",
                                       "incremental"]
    assert seen[-1].il.novel_labels is not None  # that one is the loop's
    assert all(c.lovasz == 0.5 for c in seen)
    assert seen[-1].syn.lambda_syn == proto.il_lambda_syn


@pytest.mark.parametrize("all_labels", [False, True])
def test_open_world_rounds_runs_the_rounds_asked_each_from_the_last(tiny_world, tmp_path,
                                                                     monkeypatch, all_labels):
    """``rounds`` stops the loop early (notebook 6 runs one round live); ``all_labels`` skips
    discovery and learns from every label of the round's class, the loop's comparison."""
    from real_mini.data.taxonomy import get_split
    from real_mini.experiments import open_world

    split = get_split("nuscenes")
    seen: list[TrainConfig] = []
    flagged_with: list[str] = []

    def record(cfg, force=False):
        seen.append(cfg)
        return Path(cfg.out) / "model.pt"

    def discover(init, data, split, step, *args, **kw):
        flagged_with.append(init)
        return {}, {"step": step}

    k = len(split.model_classes)
    monkeypatch.setattr(open_world, "train_or_reuse", record)
    monkeypatch.setattr(open_world, "load_checkpoint", lambda *a, **kw: (None, None))
    monkeypatch.setattr(open_world, "pick_model_threshold", lambda *a, **kw: 0.5)
    monkeypatch.setattr(open_world, "discovery_round", discover)
    monkeypatch.setattr(open_world, "save_labels", lambda path, labels: path)
    monkeypatch.setattr(open_world, "closed_confusion", lambda *a, **kw: np.ones((2, k, k)))
    rounds = open_world.open_world_rounds("nuscenes", tiny_world, "o.pt", tmp_path,
                                          rounds=2, all_labels=all_labels)
    assert [r["step"] for r in rounds] == [c.il.step for c in seen] == [1, 2]
    assert [c.init for c in seen] == ["o.pt", str(Path(seen[0].out) / "model.pt")]
    assert [Path(c.out).name for c in seen] == (["loop-all-1", "loop-all-2"] if all_labels
                                                 else ["loop-1", "loop-2"])
    if all_labels:
        assert flagged_with == [] and all(c.il.novel_labels is None for c in seen)
    else:
        assert flagged_with == [c.init for c in seen]
        assert all(c.il.novel_labels is not None for c in seen)
        assert all(r["threshold"] == 0.5 for r in rounds)
