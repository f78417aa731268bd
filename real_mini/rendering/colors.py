"""Per-point colours: class palettes, scalar colour maps and unknown highlighting.

Every function returns a (N, 3) uint8 array, which both renderers take as is.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np

from real_mini.data.taxonomy import UNKNOWN_RGB

#: colour of void / unmapped points.
IGNORE_RGB = (180, 180, 180)
#: what non-highlighted points are blended toward by ``highlight(dim=...)``.
DIM_RGB = (225, 225, 225)
#: colours for a class whose palette colour nearly repeats an earlier class's (the nuScenes
#: devkit paints car, trailer, truck, bus and construction vehicle in five oranges)
DISTINCT_RGB = ((0, 128, 128), (148, 0, 211), (255, 215, 0), (139, 69, 19), (128, 128, 0),
                (0, 90, 255), (128, 0, 0), (70, 70, 70))
#: RGB distance below which two class colours count as the same colour in a figure; the
#: figures blend known classes halfway to grey, which halves every distance (at 40, a muted
#: bicycle and a muted truck ended 22 apart, the same khaki to the eye; at 50 the KITTI
#: traffic-sign took a violet next to truck's purple)
TWIN_DIST = 60.0


def place_colors(palette: np.ndarray, order: Sequence[int], options: Callable[[int], list],
                 refuse: Callable[[np.ndarray], bool] = lambda c: False,
                 name: Callable[[int], str] = str) -> np.ndarray:
    """A copy of ``palette`` where each class of ``order`` in turn takes the first of its
    ``options`` (then of :data:`DISTINCT_RGB`) at least :data:`TWIN_DIST` from every colour
    placed before it and not ``refuse``-d; the classes not in ``order`` keep theirs."""
    pal = np.array(palette, copy=True)
    placed: list[np.ndarray] = []
    for i in order:
        choices = [np.asarray(c, np.int64) for c in (*options(i), *DISTINCT_RGB)]
        free = [c for c in choices
                if all(np.linalg.norm(c - q) >= TWIN_DIST for q in placed) and not refuse(c)]
        if not free:  # a taxonomy with more classes than free colours: say so, go on
            warnings.warn(f"no free colour left for class {name(i)!r}; it repeats a nearby "
                          "one", stacklevel=2)
        pal[i] = (free or choices)[0]
        placed.append(pal[i].astype(np.int64))
    return pal


def distinct_palette(palette: np.ndarray) -> np.ndarray:
    """A data set's (K + 1, 3) palette (row 0 unlabelled) with near-twin class colours
    told apart: each class within :data:`TWIN_DIST` of a class before it takes the first
    free colour of :data:`DISTINCT_RGB` (SemanticKITTI's traffic-sign is person's red,
    nuScenes' trailer is car's orange)."""
    pal = np.asarray(palette)
    return place_colors(pal, range(1, len(pal)), lambda i: [pal[i]])


def label_colors(
    labels: np.ndarray,
    palette: np.ndarray | Sequence[Sequence[int]],
    ignore_rgb: Sequence[int] = IGNORE_RGB,
) -> np.ndarray:
    """Colour each point by ``palette[label]``.

    Labels < 0 (void) and labels beyond the palette get ``ignore_rgb``, so a
    prediction with an unexpected id is visible instead of raising mid-figure.
    """
    labels = np.asarray(labels).reshape(-1).astype(np.int64, copy=False)
    pal = np.asarray(palette, dtype=np.uint8).reshape(-1, 3)
    out = np.empty((len(labels), 3), dtype=np.uint8)
    out[:] = np.asarray(ignore_rgb, dtype=np.uint8)
    ok = (labels >= 0) & (labels < len(pal))
    out[ok] = pal[labels[ok]]
    return out


def score_colors(
    scores: np.ndarray,
    cmap: str = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    nan_rgb: Sequence[int] = IGNORE_RGB,
) -> np.ndarray:
    """Map scalar ``scores`` through a matplotlib colour map (NaN -> ``nan_rgb``).

    ``vmin`` / ``vmax`` default to the finite minimum / maximum; pass them
    explicitly when several panels must share one colour bar.
    """
    import matplotlib  # colormaps only; does not select a GUI backend

    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    finite = np.isfinite(s)
    if vmin is None:
        vmin = float(s[finite].min()) if finite.any() else 0.0
    if vmax is None:
        vmax = float(s[finite].max()) if finite.any() else 1.0
    span = vmax - vmin
    t = (s - vmin) / span if span > 0 else np.zeros_like(s)
    t = np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0)
    lut = (matplotlib.colormaps[cmap](np.linspace(0, 1, 256))[:, :3] * 255 + 0.5).astype(np.uint8)
    out = lut[np.round(t * 255).astype(np.int64)]
    out[~finite] = np.asarray(nan_rgb, dtype=np.uint8)
    return out


def highlight(
    rgb: np.ndarray,
    mask: np.ndarray,
    color: Sequence[int] = UNKNOWN_RGB,
    dim: float = 0.0,
) -> np.ndarray:
    """Paint ``mask`` points in ``color``; blend the others toward light grey by ``dim``.

    ``dim`` in [0, 1]: 0 keeps the other colours, 1 makes them all light grey.
    Dimming matters for SemanticKITTI, whose magenta road is close to the pink
    of the unknown class.
    """
    if not 0.0 <= dim <= 1.0:
        raise ValueError(f"dim must be in [0, 1], got {dim}")
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 3)
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    if len(mask) != len(rgb):
        raise ValueError(f"mask has {len(mask)} entries but there are {len(rgb)} colours")
    if dim > 0:
        grey = np.asarray(DIM_RGB, dtype=np.float64)
        out = (rgb.astype(np.float64) * (1 - dim) + grey * dim + 0.5).astype(np.uint8)
    else:
        out = rgb.copy()
    out[mask] = np.asarray(color, dtype=np.uint8)
    return out
