"""Build the course as a static HTML site: every notebook executed, with all its figures.

Usage: ``.venv/bin/python scripts/build_course.py [--out build/course]``

Each notebook of ``notebooks/`` is executed in that folder (so live runs already in
``notebooks/_work`` are reused; after the test suite's nbval pass nothing trains
again) and exported to one self-contained HTML page (figures embedded as data
URIs); links between notebooks point to the pages; ``index.html`` is the start
page. Formulas are typeset by a MathJax copied into the site (from the
``jupyter-server-mathjax`` package), so text, formulas and figures need no network. A widget
has no kernel on a static page: each course widget shows there as it was left, its pictures,
texts and control values (the notebooks run with ``REAL_MINI_STATIC_PAGE`` set, so each view
is displayed with that static HTML, ``widgets.live.static_html``; JupyterLab never sees it).
nbconvert's template still names require.js and mermaid on a CDN; no page uses them. The
build fails, naming the notebook and cell, when a cell raises, and
``check_site`` verifies every page: no error output, each notebook's figures
present, every link between pages resolving.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
from pathlib import Path

import nbformat
from nbconvert import HTMLExporter
from nbconvert.preprocessors import CellExecutionError, ExecutePreprocessor

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
MATHJAX = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe,local/real-mini"
#: the package ships MathJax's STIX web fonts only: use them, never the TeX ones
LOCAL_CONFIG = """MathJax.Hub.Config({"HTML-CSS": {availableFonts: [], webFont: "STIX-Web",
  imageFont: null}, CommonHTML: {}});
MathJax.Ajax.loadComplete("[MathJax]/config/local/real-mini.js");
"""


def copy_mathjax(out: Path) -> None:
    """MathJax 2 into ``out/mathjax``, with a local config that picks its STIX fonts."""
    import jupyter_server_mathjax

    src = Path(jupyter_server_mathjax.__file__).parent / "static"
    dest = out / "mathjax"
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(src, dest)
    (dest / "config" / "local").mkdir(exist_ok=True)
    (dest / "config" / "local" / "real-mini.js").write_text(LOCAL_CONFIG)


def build(out: Path, timeout: int = 1200) -> dict[str, int]:
    """Execute and export every notebook; returns {page: figures drawn} (also manifest.json)."""
    from real_mini.widgets.live import STATIC_PAGE

    os.environ[STATIC_PAGE] = "1"  # the kernels the build starts inherit it
    # a progress bar on a static page stays at its first frame ("0/12"); real_mini.progress
    # makes the notebook bars honour this switch too
    os.environ["TQDM_DISABLE"] = "1"
    out.mkdir(parents=True, exist_ok=True)
    copy_mathjax(out)
    exporter = HTMLExporter(template_name="lab", mathjax_url=MATHJAX)
    figures = {}
    for path in sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        try:
            # no widget state: a page has no kernel, so each widget shows its static HTML
            ExecutePreprocessor(timeout=timeout, store_widget_state=False).preprocess(
                nb, {"metadata": {"path": str(NOTEBOOKS)}})
        except CellExecutionError as e:
            raise SystemExit(f"{path.name}: a cell failed while building the site:\n{e}") from e
        drawn = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
                    for o in c.outputs)
        html, _ = exporter.from_notebook_node(nb)
        html = re.sub(r'href="(\d\d_\w+)\.ipynb"', r'href="\1.html"', html)
        page = out / f"{path.stem}.html"
        page.write_text(html, encoding="utf-8")
        figures[page.name] = drawn
        print(f"{page}: {page.stat().st_size:,} bytes, {drawn} figures")
    (out / "manifest.json").write_text(json.dumps(figures, indent=1))
    start = min(figures) if figures else ""
    (out / "index.html").write_text(
        f'<!doctype html><meta http-equiv="refresh" content="0; url={start}">'
        f'<a href="{start}">the real-mini course</a>\n', encoding="utf-8")
    return figures


def check_site(out: Path) -> list[str]:
    """Problems of a built site (empty when every page is whole): a notebook without its
    page, a page missing one of the figures its notebook drew, an error output, a link to
    a page that does not exist."""
    manifest = out / "manifest.json"
    if not manifest.is_file():
        return [f"{manifest}: missing; build the site first"]
    figures = json.loads(manifest.read_text())
    problems = [] if (out / MATHJAX.split("?")[0]).is_file() else ["mathjax/: missing"]
    for path in sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")):
        name = f"{path.stem}.html"
        page = out / name
        if not page.is_file() or name not in figures:
            problems.append(f"{name}: missing")
            continue
        html = page.read_text(encoding="utf-8")
        if html.count("data:image/png") < figures[name]:
            problems.append(f"{name}: {html.count('data:image/png')} of its "
                            f"{figures[name]} figures")
        if "jp-OutputArea-output" in html and "Traceback (most recent call last)" in html:
            problems.append(f"{name}: shows a traceback")
        if "unpkg.com" in html:
            problems.append(f"{name}: loads the widget manager from a CDN")
        if re.search(r"[HV]Box\(children=", html):
            problems.append(f"{name}: a widget shows as its text repr, not as what it draws")
        # nbconvert's template still loads require.js (widget views) and mermaid from a CDN;
        # the formulas must not need it
        if MATHJAX not in html or re.search(r"https?://[^\"']*mathjax", html, re.I):
            problems.append(f"{name}: does not typeset with the site's own MathJax")
        for target in re.findall(r'href="(\d\d_\w+\.html)"', html):
            if not (out / target).is_file():
                problems.append(f"{name}: links to the missing page {target}")
    return problems


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("build/course"))
    args = ap.parse_args()
    build(args.out)
    problems = check_site(args.out)
    if problems:
        sys.exit("course site incomplete:\n" + "\n".join(problems))
    print(f"course site: {args.out / 'index.html'}")


if __name__ == "__main__":
    main()
