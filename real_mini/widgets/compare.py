"""M_c | M_o | M_i side by side on one scan, each at its own λ_th, linked to its scores.

One rendered panel per model (open-set prediction, Eq. 10, at that model's λ_th;
the chosen point is a black star), and below them, for the model the λ_th slider
belongs to, its score histogram (old vs novel points, log counts) and PR curve
with λ_th marked, and the class probabilities of the chosen point under every
model. Moving λ_th re-colours that model's panel and moves both markers; moving
the point slider walks over the scan's novel points::

    cv = compare_view(dataset, {"M_c": m_c, "M_o": m_o, "M_i": m_i}, split,
                      thresholds={"M_c": th_c, "M_o": th_o, "M_i": th_i})
    cv.set(model="M_o", threshold=0.3, point=10)
    cv.point_probabilities()   # {model: {class: probability}} of the chosen point
"""

from __future__ import annotations

import html
import io
import math

import numpy as np

from real_mini.data.dataset import LidarDataset
from real_mini.data.taxonomy import IGNORE, UNKNOWN, Split
from real_mini.evaluation.evaluate import class_probabilities, predict_open
from real_mini.evaluation.metrics import binary_curve, unknown_prf
from real_mini.model.network import RealNet
from real_mini.rendering.camera import Camera
from real_mini.rendering.renderer import render_points
from real_mini.rendering.views import prediction_colors, prediction_legend
from real_mini.widgets.explorer import PredictionCache
from real_mini.widgets.live import LiveView, png_bytes

STAR = 0.25  # half size (m) of the marker drawn around the chosen point


class CompareView(LiveView):
    """The widget box; :meth:`set` and the observers drive it from code."""

    CONTROLS = ("scan", "model", "threshold", "point", "azimuth", "distance")

    def __init__(self, dataset: LidarDataset, models: dict[str, RealNet], split: Split,
                 thresholds: dict[str, float] | None = None, width: int = 480,
                 height: int = 320, device: str = "cpu", active: str | None = None) -> None:
        """``active``: the model whose λ_th the slider, the histogram and the PR curve show
        first (default: the last one)."""
        import ipywidgets as w

        if not models:
            raise ValueError("CompareView needs models, e.g. {'M_c': m_c, 'M_o': m_o}")
        if active is not None and active not in models:
            raise ValueError(f"active={active!r} is none of the models: {', '.join(models)}")
        super().__init__()
        self.dataset, self.models, self.split, self.device = dataset, models, split, device
        self.width, self.height = width, height
        self.cache = PredictionCache(dataset, models, split, device)
        self.thresholds = {name: 0.5 for name in models} | dict(thresholds or {})
        self._probs: dict[tuple[int, str], np.ndarray] = {}
        first = active or list(models)[-1]
        self.scan = w.Dropdown(options=[(n, i) for i, n in enumerate(dataset.names())], value=0,
                               description="scan")
        self.model = w.Dropdown(options=list(models), value=first, description="λ_th of")
        self.threshold = w.FloatSlider(value=self.thresholds[first], min=0.0, max=1.0,
                                       step=0.01, description="λ_th", continuous_update=False)
        self.point = w.IntSlider(value=0, min=0, max=max(len(self.novel_points()) - 1, 0),
                                 description="novel point", continuous_update=False)
        self.azimuth = w.FloatSlider(value=self._sensor_side(), min=-180, max=180, step=5,
                                     description="azimuth", continuous_update=False)
        self.distance = w.FloatSlider(value=24, min=5, max=120, step=1, description="distance",
                                      continuous_update=False)
        self.images = {name: w.Image(format="png", width=width, height=height)
                       for name in models}
        self.plots = w.Image(format="png")
        self.text = w.HTML()
        self.model.observe(self._model_changed, names="value")
        self.scan.observe(self._scan_changed, names="value")
        for name in ("threshold", "point", "azimuth", "distance"):
            getattr(self, name).observe(self.on_change, names="value")
        titles = [w.HTML(f"<b>{html.escape(n)}</b>") for n in models]
        panels = w.HBox([w.VBox([t, self.images[n]]) for t, n in zip(titles, models,
                                                                       strict=True)])
        controls = w.HBox([w.VBox([self.scan, self.model, self.threshold]),
                           w.VBox([self.point, self.azimuth, self.distance])])
        self.widget = w.VBox([controls, self.text, panels, self.plots])
        self.refresh()

    # ------------------------------------------------------------------ state
    def novel_points(self) -> np.ndarray:
        """Indices of the current scan's novel points (all points if it has none)."""
        gt = self.cache.get(self.scan.value, list(self.models)[0]).gt
        idx = np.flatnonzero(gt == UNKNOWN)
        return idx if idx.size else np.arange(len(gt))

    def chosen_point(self) -> int:
        idx = self.novel_points()
        return int(idx[min(self.point.value, len(idx) - 1)])

    def _sensor_side(self) -> float:
        c = self.dataset[self.scan.value].xyz[self.novel_points()].mean(0)
        return float(round(math.degrees(math.atan2(-c[1], -c[0])) / 5) * 5)

    def _model_changed(self, change: dict) -> None:
        """The λ_th slider now belongs to another model: show that model's λ_th."""
        busy, self._busy = self._busy, True  # inside set() it stays set
        try:
            self.threshold.value = self.thresholds[self.model.value]
        finally:
            self._busy = busy
        self.on_change()

    def _scan_changed(self, change: dict) -> None:
        """Another scan: its novel points for the point slider, the camera on them."""
        busy, self._busy = self._busy, True
        try:
            self.point.max = max(len(self.novel_points()) - 1, 0)
            self.point.value = min(self.point.value, self.point.max)
            self.azimuth.value = self._sensor_side()
        finally:
            self._busy = busy
        self.on_change()

    def set(self, **values) -> CompareView:
        """As :meth:`LiveView.set`; ``model`` is applied first, so ``threshold`` given with
        it is that model's λ_th (and ``scan`` before ``point``)."""
        first = [k for k in ("scan", "model") if k in values]
        return super().set(**{k: values[k] for k in first},
                           **{k: v for k, v in values.items() if k not in first})

    def point_probabilities(self, top: int = 4) -> dict[str, dict[str, float]]:
        """The ``top`` class probabilities of the chosen point under every model."""
        i, names = self.chosen_point(), self.split.model_classes
        out = {}
        for name, model in self.models.items():
            key = (self.scan.value, name)
            if key not in self._probs:
                self._probs[key] = class_probabilities(model, self.dataset[key[0]], self.device)
            p = self._probs[key][i]
            order = np.argsort(-p)[:top]
            out[name] = {names[j] if j < len(names) else f"id {j}": float(p[j]) for j in order}
        return out

    def metrics(self, name: str) -> dict:
        """What ``name`` does with the novel points at its λ_th: the share of them it calls
        each class (``shares``, model-id names, "unknown" for Eq. 10's flag) and the
        precision / recall of its unknown."""
        p, th = self.cache.get(self.scan.value, name), self.thresholds[name]
        answers = predict_open(p.pred, p.score, th)[p.gt == UNKNOWN]
        ids, counts = np.unique(answers, return_counts=True)
        order = np.argsort(-counts)
        shares = {self.split.model_classes[int(ids[k])]: float(counts[k] / answers.size)
                  for k in order}
        keep = p.gt != IGNORE
        return {"shares": shares, **unknown_prf(p.gt[keep] == UNKNOWN, p.score[keep] >= th)}

    # ---------------------------------------------------------------- drawing
    def camera(self) -> Camera:
        c = self.dataset[self.scan.value].xyz[self.novel_points()].mean(0)
        return Camera.orbit(self.azimuth.value, 32.0, self.distance.value,
                            center=(float(c[0]), float(c[1]), float(c[2])))

    def render(self, name: str) -> np.ndarray:
        """``name``'s open-set prediction at its λ_th, the chosen point as a black star."""
        p, xyz = self.cache.get(self.scan.value, name), self.dataset[self.scan.value].xyz
        rgb = prediction_colors(predict_open(p.pred, p.score, self.thresholds[name]),
                                self.split)
        t = np.linspace(-STAR, STAR, 9)
        star = np.concatenate([np.stack([t * (a == 0), t * (a == 1), t * (a == 2)], 1)
                               for a in range(3)]) + xyz[self.chosen_point()]
        return render_points(np.concatenate([xyz, star]),
                             np.concatenate([rgb, np.zeros((len(star), 3), np.uint8)]),
                             self.camera(), self.width, self.height, 3.0)

    def plot(self):
        """Score histogram and PR curve of the λ_th model with its λ_th marked, and the
        chosen point's class probabilities under every model."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        name, th = self.model.value, self.thresholds[self.model.value]
        p = self.cache.get(self.scan.value, name)
        keep = p.gt != IGNORE
        novel, score = p.gt[keep] == UNKNOWN, p.score[keep]
        fig = Figure(figsize=(13.0, 3.2), dpi=90, layout="constrained")
        FigureCanvasAgg(fig)
        hist, pr, bars = fig.subplots(1, 3)
        bins = np.linspace(0, 1, 41)
        hist.hist(score[~novel], bins, color="#4a78c2", alpha=0.7, label="old-class points")
        hist.hist(score[novel], bins, color="#e6197f", alpha=0.7, label="novel points")
        hist.axvline(th, color="black", lw=1.5)
        hist.set_yscale("log")
        hist.set_title(f"{name}: unknown score ({p.method}), λ_th = {th:.2f}", fontsize=9)
        hist.legend(fontsize=7)
        if novel.any() and (~novel).any():
            tp, fp, _ = binary_curve(novel, score)
            precision, recall = tp / (tp + fp), tp / novel.sum()
            m = unknown_prf(novel, score >= th)
            pr.plot(recall, precision, color="#e6197f")
            pr.plot([m["recall"]], [m["precision"]], "ko")
            pr.set_xlim(0, 1)
            pr.set_ylim(0, 1)
        pr.set_xlabel("recall", fontsize=8)
        pr.set_ylabel("precision", fontsize=8)
        pr.set_title(f"{name}: PR curve of this scan, the dot at λ_th", fontsize=9)
        probs = self.point_probabilities()
        classes = list(dict.fromkeys(c for d in probs.values() for c in d))
        width = 0.8 / len(probs)
        for k, (model, d) in enumerate(probs.items()):
            bars.bar(np.arange(len(classes)) + k * width, [d.get(c, 0.0) for c in classes],
                     width, label=model)
        bars.set_xticks(np.arange(len(classes)) + 0.4 - width / 2, classes, rotation=30,
                        fontsize=7, ha="right")
        bars.set_ylim(0, 1)
        bars.set_title(f"class probabilities of the star (point {self.chosen_point()})",
                       fontsize=9)
        bars.legend(fontsize=7)
        return fig

    def refresh(self) -> None:
        with self._draw_lock:
            self.thresholds[self.model.value] = float(self.threshold.value)
            images = {name: png_bytes(self.render(name)) for name in self.models}
            buf = io.BytesIO()
            self.plot().savefig(buf, format="png")
            lines = []
            for name in self.models:
                m = self.metrics(name)
                said = ", ".join(f"{v:.0%} {html.escape(k)}" for k, v in
                                 list(m["shares"].items())[:3])
                lines.append(f"<b>{html.escape(name)}</b> (λ_th {self.thresholds[name]:.2f}): "
                             f"the novel points are {said}; unknown precision "
                             f"{m['precision']:.2f}, recall {m['recall']:.2f}")
            for name, data in images.items():
                self.images[name].value = data
            self.plots.value = buf.getvalue()
            self.text.value = "<br>".join(lines)
            self.renders += 1

    def snapshot(self):
        """The panels as one static matplotlib figure with a class legend."""
        from real_mini.rendering.figures import panels

        names = list(self.models)
        preds = [self.cache.get(self.scan.value, n) for n in names]
        labels = [predict_open(p.pred, p.score, self.thresholds[n])
                  for p, n in zip(preds, names, strict=True)]
        return panels([self.render(n) for n in names],
                      [f"{n}, λ_th = {self.thresholds[n]:.2f}" for n in names],
                      legend=prediction_legend(labels, self.split), panel_width=4.5)


def compare_view(dataset: LidarDataset, models: dict[str, RealNet], split: Split, **kwargs
                 ) -> CompareView:
    """Build a :class:`CompareView` (display it by leaving it last in a cell)."""
    return CompareView(dataset, models, split, **kwargs)
