"""``real-mini reproduce``: every experiment of the paper on our benchmark, one command.

Today it runs the OSeg experiments (Tab. 1, Tab. 2, Fig. 3, Fig. 5, Fig. 6) of
each world; the incremental-learning tables join here when that stage lands.
Results go to ``<out>/`` (``oseg_<world>.json`` / ``.md``, ``renders/``,
``runs/`` with every checkpoint, reused by the next call).
"""

from __future__ import annotations

import time
from pathlib import Path

from real_mini.data.formats import write_bytes_atomic
from real_mini.errors import ConfigError
from real_mini.experiments.oseg import oseg_markdown, run_oseg


def reproduce(
    out: str = "results", mode: str = "quick", worlds: list[str] | None = None,
    data: str | None = None, format: str | None = None, device: str = "cpu",
    force: bool = False,
) -> str:
    """Run the experiments; returns the Markdown summary (also written to ``<out>/summary.md``)."""
    worlds = list(worlds or ["kitti", "nuscenes"])
    if data is not None:
        if format is None:
            raise ConfigError("--data needs --format semantickitti|nuscenes")
        worlds = ["kitti" if format == "semantickitti" else "nuscenes"]
    t0 = time.time()
    parts = [f"# real-mini reproduce ({mode})", ""]
    for world in worlds:
        result = run_oseg(world, out, mode, data=data, device=device, force=force)
        parts.append(oseg_markdown(result))
    parts.append(f"Total wall time: {time.time() - t0:.0f} s on this machine.")
    summary = "\n".join(parts) + "\n"
    write_bytes_atomic(Path(out) / "summary.md", summary.encode())
    return summary
