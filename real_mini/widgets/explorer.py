"""An ipywidgets explorer of open-set predictions, rendered off-screen (no window, no plug-in).

Pick a scan, a model stage (e.g. ``{"M_c": closed_model, "M_o": open_model}``),
a colouring (ground truth, closed-set, open-set, unknown score), the threshold
λ_th of Eq. 10 and an orbit camera; every change re-renders the scan with
:func:`real_mini.rendering.render_points` and updates an ``ipywidgets.Image``
with PNG bytes. The precision / recall / IoU of the unknown at λ_th are shown
live (:func:`real_mini.evaluation.metrics.unknown_prf`).

Model predictions are computed once per (scan, stage) by
:class:`PredictionCache`; slider moves only re-colour and re-render.

Slider moves are drawn by :class:`~real_mini.widgets.live.LiveView`'s
drawing thread (the latest state only, never blocking the kernel). Everything
is callable from code, so notebooks run headless under nbval
(:meth:`Explorer.set` renders synchronously)::

    ex = explore(dataset, {"M_c": m_c, "M_o": m_o}, split)
    ex.set(stage="M_o", coloring="open-set", threshold=0.4)
    ex.metrics()          # {'precision': ..., 'recall': ..., 'iou': ...}
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import numpy as np

from real_mini.data.dataset import LidarDataset, model_labels
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import predict_open, predict_scan
from real_mini.evaluation.metrics import unknown_prf
from real_mini.model.network import RealNet
from real_mini.rendering.camera import Camera
from real_mini.rendering.colors import score_colors
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import prediction_colors, prediction_legend
from real_mini.widgets.live import LiveView, fallback_note, png_bytes, swatches_html

COLORINGS = ("ground truth", "closed-set", "open-set", "unknown score")
SCORE_CMAP = "viridis"


@dataclass
class Prediction:
    """What one model says about one scan (model ids, see :mod:`real_mini.data.taxonomy`)."""

    gt: np.ndarray  # eval view: novel -> UNKNOWN (0), void -> IGNORE
    pred: np.ndarray  # closed-set prediction (Eq. 9)
    score: np.ndarray  # unknown score in [0, 1]: REAL's unknown softmax, or MSP for r = 0
    method: str  # "real" or "msp"


def score_method(model: RealNet) -> str:
    """REAL's unknown channel when the model has redundancy classifiers, else MSP."""
    return "real" if model.config.num_redundant > 0 else "msp"


class PredictionCache:
    """Predictions per (scan index, stage name), computed on first use."""

    def __init__(self, dataset: LidarDataset, models: dict[str, RealNet], split: Split,
                 device: str = "cpu") -> None:
        self.dataset, self.models, self.split, self.device = dataset, models, split, device
        self._store: dict[tuple[int, str], Prediction] = {}

    def __len__(self) -> int:
        return len(self._store)

    def get(self, scan_index: int, stage: str) -> Prediction:
        key = (int(scan_index), stage)
        if key not in self._store:
            scan, model = self.dataset[key[0]], self.models[stage]
            method = score_method(model)
            r = predict_scan(model, scan, method, self.split.num_old, self.device)
            gt = model_labels(scan, self.split, "eval")
            self._store[key] = Prediction(gt, r["pred"], r["score"], method)
        return self._store[key]


def coloring_labels(p: Prediction, coloring: str, threshold: float) -> np.ndarray | None:
    """Model-id labels shown by a label colouring (None for the score colouring)."""
    if coloring == "ground truth":
        return p.gt
    if coloring == "closed-set":
        return p.pred
    if coloring == "open-set":
        return predict_open(p.pred, p.score, threshold)
    if coloring == "unknown score":
        return None
    raise ValueError(f"colouring {coloring!r} unknown; use one of {', '.join(COLORINGS)}")


def point_colors(p: Prediction, coloring: str, threshold: float, split: Split) -> np.ndarray:
    """(N, 3) uint8 colours: class palette with unknown in pink, or the score colour map."""
    labels = coloring_labels(p, coloring, threshold)
    if labels is None:
        return score_colors(p.score, SCORE_CMAP, vmin=0.0, vmax=1.0)
    return prediction_colors(labels, split)


def threshold_metrics(p: Prediction, threshold: float) -> dict[str, float]:
    """Precision / recall / IoU of the unknown (novel = positive) at λ_th, labelled points."""
    keep = p.gt != IGNORE
    return unknown_prf(p.gt[keep] == UNKNOWN, p.score[keep] >= threshold)


def legend_html(p: Prediction, coloring: str, threshold: float, split: Split) -> str:
    """Colour swatches of the classes present in the current colouring."""
    labels = coloring_labels(p, coloring, threshold)
    if labels is None:
        return (f"<b>unknown score</b> ({p.method}), colour map {SCORE_CMAP}: "
                "0 = dark purple … 1 = yellow")
    shown = [int(i) for i in np.unique(labels) if i != IGNORE]
    rgb = prediction_colors(np.array(shown, dtype=np.int64), split, dim=0.0)
    return swatches_html([(split.model_classes[i], c) for i, c in zip(shown, rgb, strict=True)])


def object_centre(p: Prediction, xyz: np.ndarray) -> tuple[float, float, float]:
    """Centre of the novel points of the scan (the sensor when there are none)."""
    mask = p.gt == UNKNOWN
    if not mask.any():
        return (0.0, 0.0, 0.0)
    c = xyz[mask].mean(0)
    return (float(c[0]), float(c[1]), float(c[2]))


class Explorer(LiveView):
    """The widget box; :meth:`set` and the ``on_*`` observers drive it from code."""

    CONTROLS = ("scan", "stage", "coloring", "threshold", "azimuth", "elevation", "distance")

    def __init__(
        self, dataset: LidarDataset, models: dict[str, RealNet], split: Split,
        width: int = 960, height: int = 600, point_size: float = 3.0, threshold: float = 0.5,
        device: str = "cpu", backend_name: str | None = None,
    ) -> None:
        import ipywidgets as w

        if not models:
            raise ValueError("Explorer needs at least one model, e.g. {'M_c': model}")
        super().__init__()
        self.dataset, self.split = dataset, split
        self.width, self.height, self.point_size = width, height, point_size
        self.backend_name = backend_name  # None: the process-wide renderer (Open3D if it works)
        self.cache = PredictionCache(dataset, models, split, device)
        stage = list(models)[-1]
        self.scan = w.Dropdown(options=[(n, i) for i, n in enumerate(dataset.names())], value=0,
                               description="scan")
        self.stage = w.Dropdown(options=list(models), value=stage, description="model")
        self.coloring = w.Dropdown(options=list(COLORINGS), value="open-set",
                                   description="colour")
        self.threshold = w.FloatSlider(value=threshold, min=0.0, max=1.0, step=0.01,
                                       description="λ_th", continuous_update=False)
        az = self._focus_azimuth(0, stage)
        self.azimuth = w.FloatSlider(value=az, min=-180, max=180, step=5, description="azimuth",
                                     continuous_update=False)
        self.elevation = w.FloatSlider(value=32, min=5, max=89, step=1, description="elevation",
                                       continuous_update=False)
        self.distance = w.FloatSlider(value=24, min=5, max=120, step=1, description="distance",
                                      continuous_update=False)
        self.image = w.Image(format="png", width=width, height=height)
        self.text = w.HTML()
        self.legend = w.HTML()
        for ctl in (self.scan, self.stage, self.coloring, self.threshold, self.azimuth,
                    self.elevation, self.distance):
            ctl.observe(self.on_change, names="value")
        controls = w.HBox([w.VBox([self.scan, self.stage, self.coloring, self.threshold]),
                           w.VBox([self.azimuth, self.elevation, self.distance])])
        self.widget = w.VBox([controls, self.text, self.image, self.legend])
        self.refresh()

    # ------------------------------------------------------------------ state
    def _focus_azimuth(self, scan_index: int, stage: str) -> float:
        c = object_centre(self.cache.get(scan_index, stage), self.dataset[scan_index].xyz)
        return float(round(math.degrees(math.atan2(-c[1], -c[0])) / 5) * 5) if any(c) else 180.0

    @property
    def prediction(self) -> Prediction:
        return self.cache.get(self.scan.value, self.stage.value)

    def camera(self) -> Camera:
        centre = object_centre(self.prediction, self.dataset[self.scan.value].xyz)
        return Camera.orbit(self.azimuth.value, self.elevation.value, self.distance.value,
                            center=centre)

    def metrics(self) -> dict[str, float]:
        """Precision / recall / IoU of the unknown at the current λ_th."""
        return threshold_metrics(self.prediction, self.threshold.value)

    def render(self) -> np.ndarray:
        """The current view as an (H, W, 3) uint8 image."""
        p = self.prediction
        rgb = point_colors(p, self.coloring.value, self.threshold.value, self.split)
        xyz = self.dataset[self.scan.value].xyz
        return render_points(xyz, rgb, self.camera(), self.width, self.height, self.point_size,
                             backend_name=self.backend_name)

    def refresh(self) -> None:
        """Re-colour, re-render and update the text for the current controls."""
        with self._draw_lock:
            p = self.prediction
            m = self.metrics()
            n_unknown = int((p.gt == UNKNOWN).sum())
            image = png_bytes(self.render())
            text = (
                f"<b>{html.escape(self.stage.value)}</b> ({p.method} score) · λ_th = "
                f"{self.threshold.value:.2f} · unknown precision {m['precision']:.3f} · recall "
                f"{m['recall']:.3f} · IoU {m['iou']:.3f} · {n_unknown} novel points in this scan")
            text += fallback_note(self.backend_name)
            self.legend.value = legend_html(p, self.coloring.value, self.threshold.value,
                                            self.split)
            self.image.value = image
            self.text.value = text
            self.renders += 1

    def snapshot(self):
        """The current view as a matplotlib figure with title and class legend (static)."""
        from real_mini.rendering.figures import panels

        p, th = self.prediction, self.threshold.value
        title = f"{self.stage.value}, {self.coloring.value}, λ_th = {th:.3f}"
        labels = coloring_labels(p, self.coloring.value, th)
        if labels is None:
            bar = {"cmap": SCORE_CMAP, "vmin": 0.0, "vmax": 1.0,
                   "label": f"unknown score ({p.method})"}
            return panels([self.render()], [title], colorbar=bar)
        legend = prediction_legend([labels], self.split)
        return panels([self.render()], [title], legend=legend, panel_width=8.0)


def explore(
    dataset: LidarDataset, models: dict[str, RealNet], split: Split, **kwargs
) -> Explorer:
    """Build an :class:`Explorer` (display it by leaving it last in a cell)."""
    return Explorer(dataset, models, split, **kwargs)
