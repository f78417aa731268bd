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
    by_model = {str(Path(t.args[0].out) / "model.pt"): t.name for t in tasks
                if t.name.startswith("train ")}
    for t in tasks:
        if t.name.startswith("train ") and t.args[0].init:
            assert t.needs == (by_model[t.args[0].init],)
    names = [t.name for t in tasks]
    # the chain with the open-world loop first: its M_c and upper bound lead the list
    assert names[:2] == ["train nuscenes/closed", "train nuscenes/upper"]
    assert names.index("loop nuscenes") < names.index("oseg nuscenes")
    stages = {t.name: t for t in tasks if not t.name.startswith("train ")}
    assert set(stages) == {"oseg kitti", "il kitti", "oseg nuscenes", "il nuscenes",
                           "loop nuscenes"}
    assert stages["il nuscenes"].inputs == {"oseg": "oseg nuscenes"}
    assert "train nuscenes/il-seq-4" in stages["il nuscenes"].needs
    assert stages["loop nuscenes"].needs == ("train nuscenes/open-real",)
    assert len(stages["oseg kitti"].needs) == 3  # M_c, the upper bound, M_o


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
    """At the protocol's fixed thread count, --jobs 2 trains and evaluates every model of the
    nuScenes world's graph (M_c to the loop) to the same numbers as --jobs 1."""
    from real_mini.experiments.reproduce import reproduce

    proto = _probe_protocol()
    for jobs in (1, 2):
        summary = reproduce(str(tmp_path / f"jobs{jobs}"), "probe", ["nuscenes"], jobs=jobs,
                            protocol=proto)
        assert "open-world loop" in summary
    one, two = _numbers(tmp_path / "jobs1"), _numbers(tmp_path / "jobs2")
    assert sorted(one) == ["il_nuscenes.json", "open_world_nuscenes.json",
                           "oseg_nuscenes.json"]
    assert one == two
