"""``real-mini reproduce``: every experiment of the paper on our benchmark, one command.

For each world: the OSeg experiments (Tab. 1, Tab. 2, Fig. 3, Fig. 5 renders, Fig. 6 sweeps)
and then the incremental-learning ones (Tab. 3 / Tab. 4, and on the nuScenes
world Tab. 5, Fig. 7 and the open-world loop of discovered objects). Results
go to ``<out>/`` (``oseg_<world>.*``, ``il_<world>.*``, ``open_world_<world>.*``,
``summary.md``, ``renders/``, and ``runs/`` with every checkpoint, reused by the
next call, so a second run only evaluates).

The work is a task graph (:mod:`real_mini.experiments.jobs`): every training run
of :func:`~real_mini.experiments.oseg.oseg_runs` and
:func:`~real_mini.experiments.incremental.il_runs` is a task, then each world's
OSeg, IL and open-world stages evaluate what those runs trained. ``jobs`` tasks
run side by side, each at the protocol's ``threads``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.generate import generate_world
from real_mini.data.taxonomy import get_split
from real_mini.data.worlds import WORLDS, world_for_format
from real_mini.errors import ConfigError
from real_mini.experiments.incremental import il_markdown, il_runs, run_il
from real_mini.experiments.jobs import Task, run_tasks
from real_mini.experiments.open_world import (
    open_world_markdown,
    open_world_rounds,
    write_open_world,
)
from real_mini.experiments.oseg import (
    PROTOCOLS,
    Protocol,
    oseg_runs,
    run_oseg,
    train_or_reuse,
)
from real_mini.experiments.oseg_tables import oseg_markdown
from real_mini.experiments.ship import ship, shipped_models
from real_mini.training.config import TrainConfig


def has_loop(world: str, data: str | None = None) -> bool:
    """The open-world loop runs on a synthetic world with more than one novel class."""
    return len(get_split(world).novel) > 1 and data is None


def _train_tasks(world: str, planned: dict[str, TrainConfig], force: bool,
                 by_model: dict[str, str], data_task: tuple[str, ...]) -> list[Task]:
    """One task per run: a run from scratch waits for its world (``data_task``), a run that
    starts from another's ``model.pt`` for that run. ``by_model`` maps each planned run's
    ``model.pt`` to its task, and grows with these."""
    tasks = []
    for c in planned.values():
        name = f"train {world}/{Path(c.out).name}"
        if c.init and c.init not in by_model:  # reproduce starts every run from one of its own
            raise ConfigError(f"{name} starts from {c.init}, which no planned run trains")
        tasks.append(Task(name, train_or_reuse, (c, force),
                          needs=(by_model[c.init],) if c.init else data_task))
        by_model[str(Path(c.out) / "model.pt")] = name
    return tasks


def reproduce_tasks(worlds: list[str], out: str, mode: str, data: str | None = None,
                    device: str = "cpu", force: bool = False,
                    protocol: Protocol | None = None) -> list[Task]:
    """The task graph of :func:`reproduce`, in priority order: generating the worlds, the
    runs from scratch (M_c, the upper bounds; the world with the open-world loop, the longest
    chain, first), the runs that start from them, the open-world loops, each world's OSeg
    stage, the IL runs, the IL stages, and the loops' results beside Tab. 5. ``protocol``
    replaces the one ``mode`` names (``mode`` then only labels the results)."""
    if protocol is None and mode not in PROTOCOLS:
        raise ConfigError(f"mode {mode!r} unknown; use quick or full")
    protocol = protocol or PROTOCOLS[mode]
    order = sorted(worlds, key=lambda w: not has_loop(w, data))
    made, oseg_train, il_train, loops, oseg_stages, il_stages, written = ([] for _ in range(7))
    by_model: dict[str, str] = {}
    for world in order:
        proto = protocol.for_world(world)
        root, data_task = Path(data) if data else Path(out) / "worlds" / world, ()
        if data is None:
            made.append(Task(f"world {world}", generate_world, (world, str(root), proto.sizes),
                             {"seed": proto.seed, "force": force, "progress": False}))
            data_task = (made[-1].name,)
        opened = oseg_runs(world, root, out, proto, device)
        oseg_tasks = _train_tasks(world, opened, force, by_model, data_task)
        oseg_train += oseg_tasks
        open_real = str(Path(opened["open:real"].out) / "model.pt")
        il_tasks = _train_tasks(world, il_runs(world, root, out, proto, open_real, device),
                                force, by_model, data_task)
        il_train += il_tasks
        kw = {"device": device, "force": force, "protocol": protocol}
        oseg_stages.append(Task(f"oseg {world}", run_oseg, (world, out, mode),
                                {**kw, "data": data},
                                needs=tuple(t.name for t in oseg_tasks)))
        il_stages.append(Task(f"il {world}", run_il, (), {**kw, "out": out, "mode": mode},
                              needs=tuple(t.name for t in il_tasks),
                              inputs={"oseg": f"oseg {world}"}))
        if has_loop(world, data):
            loops.append(Task(f"loop {world}", open_world_rounds,
                              (world, str(root), open_real, out, mode), kw,
                              needs=(by_model[open_real],)))
            written.append(Task(f"loop result {world}", write_open_world, (world,),
                                {"out": out},
                                inputs={"rounds": f"loop {world}", "il": f"il {world}"}))
    def from_scratch(t: Task) -> bool:
        return not any(n.startswith("train ") for n in t.needs)

    scratch = [t for t in oseg_train if from_scratch(t)]
    started = [t for t in oseg_train if not from_scratch(t)]
    return made + scratch + started + loops + oseg_stages + il_train + il_stages + written


def _with_training_times(oseg: dict, seconds: dict[str, float], out: str) -> dict:
    """The OSeg result with the times of the tasks that made its world and trained its runs
    (its stage found them done), rewritten to ``<out>/oseg_<world>.json`` and ``.md``."""
    world, trained = oseg["world"], {}
    for name, sec in seconds.items():
        run = name.removeprefix(f"train {world}/")
        if run == name or run.startswith("il-"):
            continue
        key = {"closed": "train closed", "upper": "train upper"}.get(
            run, "train open, further seeds" if "-seed" in run else "train open")
        trained[key] = trained.get(key, 0.0) + sec
    if f"world {world}" in seconds:
        trained["data"] = seconds[f"world {world}"]
    times = {**oseg["timings_s"], **{k: round(v, 1) for k, v in trained.items()}}
    oseg = {**oseg, "timings_s": times}
    write_json_atomic(Path(out) / f"oseg_{world}.json", oseg)
    write_bytes_atomic(Path(out) / f"oseg_{world}.md", oseg_markdown(oseg).encode())
    return oseg


def reproduce(
    out: str = "results", mode: str = "quick", worlds: list[str] | None = None,
    data: str | None = None, format: str | None = None, device: str = "cpu",
    force: bool = False, ship_to: str | None = None, jobs: int | None = None,
    protocol: Protocol | None = None,
) -> str:
    """Run the experiments; returns the Markdown summary (also written to ``<out>/summary.md``).

    ``jobs`` tasks run side by side (default: the protocol's); each trains and evaluates at
    the protocol's ``threads``, or, where it fixes none, at the cores shared out among the
    jobs (the numbers then depend on ``jobs``). ``protocol`` replaces the one ``mode`` names.
    """
    worlds = list(worlds or WORLDS)
    if data is not None:
        worlds = [world_for_format(format).name]  # real data takes its format's world split
    t0 = time.time()
    tasks = reproduce_tasks(worlds, out, mode, data, device, force, protocol)
    proto = protocol or PROTOCOLS[mode]
    jobs = proto.jobs if jobs is None else jobs
    if jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, not {jobs}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    threads = proto.threads or (max(1, (cores or 1) // jobs) if jobs > 1 else None)
    results, seconds = run_tasks(tasks, jobs, threads)
    wall = time.time() - t0
    parts = [f"# real-mini reproduce ({mode})", ""]
    timings = []
    for world in worlds:
        oseg = _with_training_times(results[f"oseg {world}"], seconds, out)
        il = results[f"il {world}"]
        trained = [s for name, s in seconds.items() if name.startswith(f"train {world}/")]
        timings += [(f"{world} training ({len(trained)} runs)", sum(trained)),
                    (f"{world} OSeg evaluation and figures", seconds[f"oseg {world}"]),
                    (f"{world} IL evaluation and figures", seconds[f"il {world}"])]
        parts.append(oseg_markdown(oseg))
        parts.append(il_markdown(il, get_split(world)))
        if ship_to and data is None:
            ship(shipped_models(oseg, il), world, ship_to, force=force)
        if f"loop {world}" in results:
            parts.append(open_world_markdown(results[f"loop result {world}"], get_split(world)))
            timings.append((f"{world} open-world loop", seconds[f"loop {world}"]))
    parts += ["### Time per stage", "", "| stage | seconds |", "|---|---|"]
    parts += [f"| {name} | {sec:.0f} |" for name, sec in timings]
    parts.append("")
    each = f"{threads} thread{'s' if (threads or 0) > 1 else ''}"
    side = (f", {jobs} tasks side by side at {each} each ({sum(seconds.values()):.0f} s of "
            "task time)" if jobs > 1 else f", one task at a time at {each}" if threads else "")
    parts.append(f"Total wall time: {wall:.0f} s on this machine{side}.")
    summary = "\n".join(parts) + "\n"
    write_bytes_atomic(Path(out) / "summary.md", summary.encode())
    return summary
