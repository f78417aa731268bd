"""``real-mini reproduce``: every experiment of the paper on our benchmark, one command.

For each world: the OSeg experiments (Tab. 1, Tab. 2, Fig. 3, Fig. 5 renders, Fig. 6 sweeps)
and then the incremental-learning ones (Tab. 3 / Tab. 4, and on the nuScenes
world Tab. 5, Fig. 7 and the open-world loop of discovered objects). Results
go to ``<out>/`` (``oseg_<world>.*``, ``il_<world>.*``, ``open_world_<world>.*``,
``summary.md``, ``renders/``, and ``runs/`` with every checkpoint, reused by the
next call, so a second run only evaluates).
"""

from __future__ import annotations

import time
from pathlib import Path

from real_mini.data.formats import write_bytes_atomic
from real_mini.data.taxonomy import get_split
from real_mini.data.worlds import WORLDS, world_for_format
from real_mini.experiments.incremental import il_markdown, run_il
from real_mini.experiments.open_world import open_world_markdown, run_open_world
from real_mini.experiments.oseg import run_oseg
from real_mini.experiments.oseg_tables import oseg_markdown
from real_mini.experiments.ship import ship, shipped_models


def reproduce(
    out: str = "results", mode: str = "quick", worlds: list[str] | None = None,
    data: str | None = None, format: str | None = None, device: str = "cpu",
    force: bool = False, ship_to: str | None = None,
) -> str:
    """Run the experiments; returns the Markdown summary (also written to ``<out>/summary.md``)."""
    worlds = list(worlds or WORLDS)
    if data is not None:
        worlds = [world_for_format(format).name]  # real data takes its format's world split
    t0 = time.time()
    parts = [f"# real-mini reproduce ({mode})", ""]
    timings = []
    for world in worlds:
        t = time.time()
        result = run_oseg(world, out, mode, data=data, device=device, force=force)
        parts.append(oseg_markdown(result))
        timings.append((f"{world} OSeg", time.time() - t))
        t = time.time()
        il = run_il(result, out, mode, device=device, force=force)
        if ship_to and data is None:
            ship(shipped_models(result, il), world, ship_to, force=force)
        parts.append(il_markdown(il, get_split(world)))
        timings.append((f"{world} IL", time.time() - t))
        if len(get_split(world).novel) > 1 and data is None:
            t = time.time()
            loop = run_open_world(result, il, out, mode, device=device, force=force)
            parts.append(open_world_markdown(loop, get_split(world)))
            timings.append((f"{world} open-world loop", time.time() - t))
    parts += ["### Time per stage", "", "| stage | seconds |", "|---|---|"]
    parts += [f"| {name} | {sec:.0f} |" for name, sec in timings]
    parts.append("")
    parts.append(f"Total wall time: {time.time() - t0:.0f} s on this machine.")
    summary = "\n".join(parts) + "\n"
    write_bytes_atomic(Path(out) / "summary.md", summary.encode())
    return summary
