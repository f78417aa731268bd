"""A task graph run on worker processes side by side: ``reproduce --jobs N``.

A :class:`Task` is a module-level function with its arguments, the tasks it waits
for (``needs``) and the tasks whose results it takes as keyword arguments
(``inputs``). :func:`run_tasks` starts, whenever a worker is free, the first task
in list order whose needs are done, so the list order is the priority.

Why processes at one thread each: on 2 cores two single-threaded trainings side by
side beat one two-threaded training after the other (the quick run's two M_c: 104 s
of wall time against 147 s; docs/results.md, session 29). Why a fixed thread count:
a run's weights depend on it (float sums in another order), so a protocol's numbers
are the same at any ``jobs`` only when every task runs at the same ``threads``.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import torch

from real_mini.errors import ConfigError


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, **kwargs, **{k: result of task v for k, v in inputs})``."""

    name: str
    fn: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    needs: tuple[str, ...] = ()
    inputs: dict[str, str] = field(default_factory=dict)

    @property
    def waits_for(self) -> set[str]:
        return set(self.needs) | set(self.inputs.values())


def check_graph(tasks: list[Task]) -> None:
    """Refuse a graph that could not finish: a name twice, or a task that waits for one
    that is not listed before it (so list order is always a valid order to run in)."""
    seen: set[str] = set()
    for t in tasks:
        if t.name in seen:
            raise ConfigError(f"task {t.name!r} is listed twice")
        missing = t.waits_for - seen
        if missing:
            raise ConfigError(f"task {t.name!r} waits for {sorted(missing)}, "
                              "which are not listed before it")
        seen.add(t.name)


def _timed(fn: Callable[..., Any], args: tuple, kwargs: dict) -> tuple[Any, float]:
    t0 = time.time()
    return fn(*args, **kwargs), time.time() - t0


def _start_worker(threads: int | None) -> None:
    if threads:
        torch.set_num_threads(threads)
    # the workers' progress bars would overwrite each other on one terminal: they go nowhere,
    # the parent logs each finished task (the trainer's per-epoch lines, on stdout, still
    # print, warnings still reach the terminal, and a task's error travels to the parent)
    sys.stderr = open(os.devnull, "w")  # noqa: SIM115 (open for the worker's lifetime)
    warnings.showwarning = _warn_to_terminal


def _warn_to_terminal(message: Warning | str, category: type[Warning], filename: str,
                      lineno: int, file: Any = None, line: str | None = None) -> None:
    sys.__stderr__.write(warnings.formatwarning(message, category, filename, lineno, line))


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the workers now: an interrupted run resumes from its last epoch (``last.pt``).
    Before Python 3.14 the pool has no public call for it."""
    stop = getattr(pool, "terminate_workers", None)
    if stop is not None:
        stop()
        return
    for process in (getattr(pool, "_processes", None) or {}).values():
        process.terminate()


def run_tasks(tasks: list[Task], jobs: int = 1, threads: int | None = None,
              log: Callable[[str], Any] = print) -> tuple[dict[str, Any], dict[str, float]]:
    """Run every task, ``jobs`` at a time, each at ``threads`` torch threads (None: as set);
    returns the results and the seconds of each task by name. ``jobs=1`` runs them in this
    process, in list order. A failing task raises its error, named in a note, once the
    tasks still running have finished (their runs are kept); an interrupt stops them at once.

    With ``jobs > 1`` the workers are spawned: a script that calls this needs the
    ``if __name__ == "__main__":`` guard.
    """
    check_graph(tasks)
    if jobs < 1:
        raise ConfigError(f"jobs must be at least 1, not {jobs}")
    results: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    t_start = time.time()

    def call_args(t: Task) -> dict:
        return {**t.kwargs, **{k: results[v] for k, v in t.inputs.items()}}

    def finished(t: Task, outcome: Callable[[], tuple[Any, float]]) -> None:
        try:
            results[t.name], seconds[t.name] = outcome()
        except Exception as e:
            e.add_note(f"(in the reproduce task {t.name!r})")
            raise
        log(f"[{time.time() - t_start:5.0f} s] {t.name}: {seconds[t.name]:.0f} s "
            f"({len(results)} of {len(tasks)} tasks done)")

    if jobs == 1:
        before = torch.get_num_threads()
        if threads:
            torch.set_num_threads(threads)
        try:
            for t in tasks:
                finished(t, lambda t=t: _timed(t.fn, t.args, call_args(t)))
        finally:
            torch.set_num_threads(before)
        return results, seconds

    waiting = list(tasks)
    running: dict[Future, Task] = {}
    # spawn, not fork: a forked child of a process whose OpenMP pool is running can hang
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_start_worker, initargs=(threads,))
    try:
        while waiting or running:
            for t in [t for t in waiting if t.waits_for <= results.keys()]:
                if len(running) == jobs:
                    break
                waiting = [w for w in waiting if w is not t]
                running[pool.submit(_timed, t.fn, t.args, call_args(t))] = t
            if not running:  # cannot happen after check_graph; never spin
                raise ConfigError(f"tasks {[t.name for t in waiting]} can never start")
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                t = running.pop(future)
                try:
                    finished(t, future.result)
                except Exception:
                    if running:
                        still = ", ".join(r.name for r in running.values())
                        log(f"{t.name} failed; waiting for {still} to finish (a finished run "
                            "is reused by the next call)")
                    raise
    except KeyboardInterrupt:
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results, seconds
