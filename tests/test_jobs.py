"""reproduce's task graph: tasks side by side give the numbers of tasks one after the other."""

import json
import operator
from pathlib import Path

import pytest

from real_mini.errors import ConfigError
from real_mini.experiments.jobs import Task, check_graph, run_tasks


def test_a_graph_that_could_not_finish_is_refused():
    with pytest.raises(ConfigError, match="'b' waits for \\['a'\\]"):
        check_graph([Task("b", int, needs=("a",)), Task("a", int)])
    with pytest.raises(ConfigError, match="'a' is listed twice"):
        check_graph([Task("a", int), Task("a", int)])
    with pytest.raises(ConfigError, match="'c' waits for \\['x'\\]"):
        check_graph([Task("a", int), Task("c", dict, inputs={"v": "x"})])
    with pytest.raises(ConfigError, match="at least 1"):
        run_tasks([Task("a", int)], jobs=0)


@pytest.mark.parametrize("jobs", [1, 2])
def test_tasks_take_the_results_they_wait_for(jobs):
    tasks = [Task("a", operator.add, (1, 2)), Task("b", operator.mul, (4, 5)),
             Task("c", dict, kwargs={"k": 0}, inputs={"a": "a", "b": "b"}),
             Task("d", sorted, ([3, 1, 2],), needs=("c",))]
    results, seconds = run_tasks(tasks, jobs=jobs, threads=1, log=lambda line: None)
    assert results == {"a": 3, "b": 20, "c": {"k": 0, "a": 3, "b": 20}, "d": [1, 2, 3]}
    assert set(seconds) == set(results) and all(s >= 0 for s in seconds.values())


def test_a_failing_task_raises_its_error_and_names_the_task():
    tasks = [Task("fine", operator.add, (1, 2)), Task("parse", int, ("not a number",)),
             Task("later", operator.add, (3, 4), needs=("parse",))]
    with pytest.raises(ValueError, match="not a number") as err:
        run_tasks(tasks, jobs=2, threads=1, log=lambda line: None)
    assert "reproduce task 'parse'" in "".join(err.value.__notes__)


def _probe_protocol():
    from real_mini.experiments.oseg import Protocol

    return Protocol({"train": 3, "val": 2, "test": 2}, 1, 1, 1, ablations=False, il_epochs=1,
                    discovery_tpr=0.7, discovery_min_points=3, jobs=2, threads=1)


def test_the_graph_trains_every_run_after_the_run_it_starts_from(tmp_path):
    from real_mini.experiments.reproduce import reproduce_tasks

    tasks = reproduce_tasks(["kitti", "nuscenes"], str(tmp_path), "probe",
                            protocol=_probe_protocol())
    check_graph(tasks)
    assert not (tmp_path / "worlds").exists()  # building the graph generates nothing
    by_model = {str(Path(t.args[0].out) / "model.pt"): t.name for t in tasks
                if t.name.startswith("train ")}
    for t in tasks:
        if t.name.startswith("train "):
            cfg = t.args[0]
            world = t.name.split()[1].split("/")[0]
            assert t.needs == ((by_model[cfg.init],) if cfg.init else (f"world {world}",))
            assert cfg.runtime.threads == 1  # the protocol's, recorded with the run
    names = [t.name for t in tasks]
    # the worlds, then the runs from scratch of the world with the loop (the longest chain)
    assert names[:4] == ["world nuscenes", "world kitti", "train nuscenes/closed",
                         "train nuscenes/upper"]
    assert names.index("loop nuscenes") < names.index("oseg nuscenes")
    stages = {t.name: t for t in tasks if not t.name.startswith(("train ", "world "))}
    assert set(stages) == {"oseg kitti", "il kitti", "oseg nuscenes", "il nuscenes",
                           "loop nuscenes", "loop result nuscenes"}
    assert stages["il nuscenes"].inputs == {"oseg": "oseg nuscenes"}
    assert "train nuscenes/il-seq-4" in stages["il nuscenes"].needs
    assert stages["loop nuscenes"].needs == ("train nuscenes/open-real",)
    assert stages["loop result nuscenes"].inputs == {"rounds": "loop nuscenes",
                                                      "il": "il nuscenes"}
    assert len(stages["oseg kitti"].needs) == 3  # M_c, the upper bound, M_o


def test_the_full_protocols_stages_wait_for_every_run_they_evaluate(tmp_path):
    """The full protocol's sweeps, ablations and further seeds are runs of the graph too, so
    no stage trains a run itself while a worker might be training it."""
    import dataclasses

    from real_mini.experiments.incremental import REAL_ABLATIONS, il_runs
    from real_mini.experiments.oseg import PROTOCOLS, oseg_runs
    from real_mini.experiments.reproduce import reproduce_tasks

    full = dataclasses.replace(PROTOCOLS["full"], sizes={"train": 3, "val": 2, "test": 2})
    tasks = {t.name: t for t in reproduce_tasks(["kitti", "nuscenes"], str(tmp_path), "full",
                                                protocol=full)}
    check_graph(list(tasks.values()))
    for world in ("kitti", "nuscenes"):
        proto, root = full.for_world(world), tmp_path / "worlds" / world
        opened = oseg_runs(world, root, tmp_path, proto)
        ran = il_runs(world, root, tmp_path, proto, str(Path(opened["open:real"].out) /
                                                        "model.pt"))
        for stage, planned in ((f"oseg {world}", opened), (f"il {world}", ran)):
            assert set(tasks[stage].needs) == {f"train {world}/{Path(c.out).name}"
                                               for c in planned.values()}
        assert all(name in ran for name in REAL_ABLATIONS)
    assert any("lambda_syn" in name for name in tasks)  # Fig. 6's sweep points
    assert "train kitti/open-real-seed2" in tasks["oseg kitti"].needs


def _numbers(folder: Path) -> dict:
    """Every result JSON of a reproduce folder without its times and paths."""
    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k != "timings_s"}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x.replace(str(folder), "OUT") if isinstance(x, str) else x
    return {p.name: strip(json.loads(p.read_text())) for p in sorted(folder.glob("*.json"))}


def test_side_by_side_gives_the_numbers_of_one_after_the_other(tmp_path):
    """At the protocol's fixed thread count, the nuScenes world's whole graph (M_c to the loop)
    trains and evaluates to the same numbers at --jobs 2, at --jobs 1, and as the experiment
    functions called one after the other."""
    import torch

    from real_mini.experiments.incremental import run_il
    from real_mini.experiments.open_world import run_open_world
    from real_mini.experiments.oseg import run_oseg
    from real_mini.experiments.reproduce import reproduce

    proto = _probe_protocol()
    for jobs in (1, 2):
        summary = reproduce(str(tmp_path / f"jobs{jobs}"), "probe", ["nuscenes"], jobs=jobs,
                            protocol=proto)
        assert "open-world loop" in summary
    before = torch.get_num_threads()
    torch.set_num_threads(proto.threads)
    try:
        out = tmp_path / "chain"
        oseg = run_oseg("nuscenes", out, "probe", protocol=proto, log=lambda *a: 0)
        il = run_il(oseg, out, "probe", protocol=proto)
        run_open_world(oseg, il, out, "probe", protocol=proto)
    finally:
        torch.set_num_threads(before)
    one, two, chain = (_numbers(tmp_path / name) for name in ("jobs1", "jobs2", "chain"))
    assert sorted(one) == ["il_nuscenes.json", "open_world_nuscenes.json",
                           "oseg_nuscenes.json"]
    assert one == two == chain
