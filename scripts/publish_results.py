"""Publish one world's results of a ``real-mini reproduce`` folder into the docs.

    python scripts/publish_results.py RUN_FOLDER --protocol full --world nuscenes

copies ``oseg_<world>.json``, ``il_<world>.json`` and ``open_world_<world>.json`` into
``docs/results/<protocol>/`` (run paths rewritten to ``runs/<protocol>/``, as the command line
in the results file's title has them), re-renders that world's sections of
``docs/results_<protocol>.md`` from those files, and (full protocol only) copies the
world's figures into ``renders/``. The header paragraph, the time table and the README
rows stay hand-edited: they say which run each row comes from. Models are shipped by
``real-mini ship``.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

from real_mini.data.formats import write_bytes_atomic, write_json_atomic
from real_mini.data.taxonomy import get_split
from real_mini.experiments.incremental import il_markdown
from real_mini.experiments.open_world import open_world_markdown
from real_mini.experiments.oseg_tables import oseg_markdown

REPO = Path(__file__).resolve().parents[1]


def _rewrite(value, old: str, new: str):
    if isinstance(value, str):
        return value.replace(old, new)
    if isinstance(value, list):
        return [_rewrite(v, old, new) for v in value]
    if isinstance(value, dict):
        return {k: _rewrite(v, old, new) for k, v in value.items()}
    return value


def world_sections(text: str, world: str) -> tuple[int, int]:
    """Line span ``[start, end)`` of the contiguous ``###`` sections about ``world``."""
    lines = text.splitlines()
    heads = [i for i, line in enumerate(lines) if line.startswith("### ")]
    mine = [i for i in heads if re.search(rf"\b{world} world\b", lines[i])]
    if not mine:
        raise SystemExit(f"no '### ... {world} world' section in the results file")
    start = mine[0]
    after = [i for i in heads if i > mine[-1]]
    end = after[0] if after else len(lines)
    if any(i not in mine for i in heads if start <= i < end):
        raise SystemExit(f"the {world} world's sections are not contiguous; edit by hand")
    return start, end


def publish(run: Path, protocol: str, world: str) -> list[Path]:
    docs = REPO / "docs"
    dest = docs / "results" / protocol
    results = {}
    for kind in ("oseg", "il", "open_world"):
        src = run / f"{kind}_{world}.json"
        if src.is_file():
            result = json.loads(src.read_text())
            # the run's paths as reproduce stored them (its --out, relative or absolute)
            for prefix in {str(run).rstrip("/") + "/", str(run.resolve()) + "/"}:
                result = _rewrite(result, prefix, f"runs/{protocol}/")
            results[kind] = result
        elif kind != "open_world" or len(get_split(world).novel) > 1:
            raise SystemExit(f"{src}: missing; the reproduce run of {world} did not finish")
    split = get_split(world)
    parts = [oseg_markdown(results["oseg"]), il_markdown(results["il"], split)]
    if "open_world" in results:
        parts.append(open_world_markdown(results["open_world"], split))
    md = docs / f"results_{protocol}.md"
    text = md.read_text()
    start, end = world_sections(text, world)  # refuses before anything is written
    lines = text.splitlines()
    new = "\n".join(p.rstrip("\n") + "\n" for p in parts).splitlines() + [""]
    written = []
    for kind, result in results.items():
        write_json_atomic(dest / f"{kind}_{world}.json", result)
        written.append(dest / f"{kind}_{world}.json")
    write_bytes_atomic(md, ("\n".join(lines[:start] + new + lines[end:]) + "\n").encode())
    written.append(md)
    if protocol == "full":  # renders/ (and the README's images) show the full protocol
        for fig in sorted((run / "renders").glob(f"*_{world}.png")):
            shutil.copyfile(fig, REPO / "renders" / fig.name)
            written.append(REPO / "renders" / fig.name)
    return written


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="the --out folder of `real-mini reproduce`")
    p.add_argument("--protocol", choices=("quick", "full"), required=True)
    p.add_argument("--world", required=True)
    a = p.parse_args()
    for path in publish(a.run, a.protocol, a.world):
        print(f"wrote {path.relative_to(REPO)}")


if __name__ == "__main__":
    main()
