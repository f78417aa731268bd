"""Figures of rendered images: titled panels, class legends, colour bars, PNG files.

Figures are built on matplotlib's Agg canvas directly (no ``pyplot``), so
nothing opens a window, no global figure list grows in long notebook
sessions, and the notebook's own matplotlib backend is left untouched. Jupyter
still shows a returned :class:`~matplotlib.figure.Figure` inline.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

Legend = Sequence[tuple[str, Sequence[int]]]


def legend_for(
    names: Sequence[str], palette_rows: np.ndarray | Sequence[Sequence[int]]
) -> list[tuple[str, tuple[int, int, int]]]:
    """Pair class names with their palette rows, for ``panels(legend=...)``."""
    rows = np.asarray(palette_rows, dtype=np.uint8).reshape(-1, 3)
    if len(rows) != len(names):
        raise ValueError(f"{len(names)} names but {len(rows)} palette rows")
    return [(str(n), tuple(int(c) for c in r)) for n, r in zip(names, rows, strict=True)]


def panels(
    images: Sequence[np.ndarray],
    titles: Sequence[str] | None = None,
    legend: Legend | None = None,
    colorbar: dict | None = None,
    ncols: int | None = None,
    panel_width: float = 6.0,
    dpi: int = 100,
    callouts: Sequence[tuple[str, tuple[float, float, float, float]]] | None = None,
    panel_legends: Sequence[Legend] | None = None,
) -> Figure:
    """Images side by side with titles, a class legend and/or a colour bar below.

    ``legend`` is a list of (name, rgb 0..255); ``colorbar`` a dict with
    ``cmap``, ``vmin``, ``vmax`` and optional ``label``. ``ncols`` defaults to
    all images in one row (up to 4). ``panel_width`` is inches per panel.
    ``callouts`` are (text, (col0, row0, col1, row1)) boxes in image pixels, drawn on
    every panel (the text on the first one only), so small objects can be found.
    ``panel_legends`` (one row of panels only) puts one legend under each panel instead,
    for panels whose colours mean different things (e.g. two data sets' palettes).
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch, Rectangle

    images = [np.asarray(im) for im in images]
    if not images:
        raise ValueError("panels() needs at least one image")
    titles = list(titles) if titles is not None else [""] * len(images)
    if len(titles) != len(images):
        raise ValueError(f"{len(images)} images but {len(titles)} titles")
    n = len(images)
    ncols = max(1, min(ncols or min(n, 4), n))
    nrows = math.ceil(n / ncols)
    if panel_legends is not None and (len(panel_legends) != n or nrows != 1 or legend):
        raise ValueError("panel_legends needs one legend per panel, one row, no legend")
    aspect = max(im.shape[0] / im.shape[1] for im in images)
    lines = max(t.count("\n") + 1 for t in titles)
    title_in = 0.35 + 0.2 * (lines - 1) if any(titles) else 0.05
    leg_cols = 1
    if legend:  # balanced rows of at most 4 entries per panel
        max_cols = 4 * ncols
        leg_cols = math.ceil(len(legend) / math.ceil(len(legend) / max_cols))
    leg_h = (0.3 * math.ceil(len(legend) / leg_cols) + 0.15) if legend else 0.0
    per_panel_cols = 3
    if panel_legends:
        leg_h = 0.3 * max(math.ceil(len(lg) / per_panel_cols) for lg in panel_legends) + 0.15
    cb_h = 0.85 if colorbar else 0.0
    fig_w = panel_width * ncols
    fig_h = nrows * (panel_width * aspect + title_in) + title_in + leg_h + cb_h + 0.05
    fig = Figure(figsize=(fig_w, fig_h), dpi=dpi)
    FigureCanvasAgg(fig)
    bottom = (leg_h + cb_h) / fig_h
    gs = fig.add_gridspec(nrows, ncols, left=0.01, right=0.99, top=1 - (title_in + 0.05) / fig_h,
                          bottom=bottom, wspace=0.02, hspace=title_in / (panel_width * aspect))
    for i, (im, title) in enumerate(zip(images, titles, strict=True)):
        ax = fig.add_subplot(gs[i // ncols, i % ncols])
        ax.imshow(im)  # default antialiasing keeps 2-px points visible when shrunk
        ax.set_axis_off()
        for text, (c0, r0, c1, r1) in callouts or ():
            ax.add_patch(Rectangle((c0, r0), c1 - c0, r1 - r0, fill=False, edgecolor="black",
                                   linewidth=1.0, linestyle=(0, (3, 2))))
            if i == 0 and text:
                right = c0 > 0.75 * im.shape[1]  # keep the text inside the image
                ax.annotate(text, (c1 if right else c0, r0), xytext=(0, 3),
                            textcoords="offset points", fontsize=8, va="bottom",
                            ha="right" if right else "left",
                            bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none",
                                  "alpha": 0.8})
        if title:
            ax.set_title(title, fontsize=12)
    for ax, lg in zip(fig.axes, panel_legends or (), strict=False):
        handles = [Patch(facecolor=np.asarray(rgb, dtype=float) / 255.0, edgecolor="0.3",
                         label=name) for name, rgb in lg]
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                  ncol=per_panel_cols, frameon=False, fontsize=10, handlelength=1.2,
                  columnspacing=1.2)
    if legend:
        handles = [Patch(facecolor=np.asarray(rgb, dtype=float) / 255.0, edgecolor="0.3",
                         label=name) for name, rgb in legend]
        # legend directly under the images, colour bar (if any) under the legend
        fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, bottom),
                   ncol=leg_cols, frameon=False, fontsize=10, handlelength=1.2,
                   columnspacing=1.2)
    if colorbar:
        width = min(0.5, 4.0 / fig_w)
        cax = fig.add_axes((0.5 - width / 2, 0.5 / fig_h, width, 0.18 / fig_h))
        norm = Normalize(colorbar["vmin"], colorbar["vmax"])
        cb = fig.colorbar(ScalarMappable(norm, colormaps[colorbar.get("cmap", "viridis")]),
                          cax=cax, orientation="horizontal")
        if colorbar.get("label"):
            cb.set_label(colorbar["label"], fontsize=10)
    return fig


def save_png(fig_or_array: Figure | np.ndarray, path: str | os.PathLike, dpi: int | None = None
             ) -> Path:
    """Write a figure or an (H, W, 3|4) uint8 image to ``path`` as PNG, atomically.

    The PNG goes to a temporary file in the same folder, then replaces
    ``path`` in one ``os.replace``, so a reader (a notebook, a web server,
    a crashed run) never sees a half-written image. Parent folders are created.
    """
    from real_mini.data.formats import atomic_path
    from real_mini.errors import RenderError

    if Path(path).suffix.lower() != ".png":  # never replace a checkpoint or a scan by an image
        raise RenderError(f"{path}: a figure goes to a .png path")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        if isinstance(fig_or_array, Figure):
            fig_or_array.savefig(f, format="png", dpi=dpi or fig_or_array.dpi,
                                 facecolor="white")
        else:
            from PIL import Image

            arr = np.asarray(fig_or_array)
            if arr.dtype != np.uint8:
                raise ValueError(f"images must be uint8 to be saved, got {arr.dtype}")
            Image.fromarray(arr).save(f, format="PNG")
    return Path(path)
