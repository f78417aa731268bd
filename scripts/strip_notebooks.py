"""Store the course notebooks stripped: no outputs except those nbval compares.

Usage: ``.venv/bin/python scripts/strip_notebooks.py EXECUTED.ipynb... --into notebooks/``

Cells marked ``# NBVAL_CHECK_OUTPUT`` keep their (small, text) outputs and
execution count, which ``pytest --nbval-lax`` compares; every other output and
execution count is removed. Pass executed copies (``jupyter nbconvert --to notebook --execute``)
to refresh the reference outputs, or the notebooks themselves to re-strip them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import nbformat

MARK = "# NBVAL_CHECK_OUTPUT"


def strip(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        keep = MARK in cell.source and bool(cell.outputs)
        # nbval treats a cell with outputs but no execution count as "unrun"
        cell.execution_count = (cell.execution_count or 1) if keep else None
        cell.outputs = [o for o in cell.outputs if keep and o.output_type == "stream"]
        for o in cell.outputs:
            o.pop("execution_count", None)
        cell.metadata = {}
    nb.metadata.pop("widgets", None)
    return nb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("notebooks", nargs="+", type=Path)
    ap.add_argument("--into", type=Path, default=None,
                    help="folder to write to (default: in place)")
    args = ap.parse_args()
    for path in args.notebooks:
        nb = strip(nbformat.read(path, as_version=4))
        out = (args.into / path.name) if args.into else path
        nbformat.write(nb, out)
        print(f"{out}: {out.stat().st_size:,} bytes")


if __name__ == "__main__":
    main()
