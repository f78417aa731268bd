"""A playground for the open-world loop's discovery step: λ_th, DBSCAN's eps and min_points.

M_o's unknown score is computed once per scan; every slider move flags the points
at λ_th (Eq. 10), groups them with :func:`~real_mini.evaluation.discovery.discover_unknowns`
(Open3D's DBSCAN), lets :func:`~real_mini.evaluation.discovery.simulate_annotator`
label the objects of the class being introduced, and redraws the scan from above
with every box (green: labelled, orange: not). The text beside it counts the
objects, the novel objects found and the false ones::

    dv = discovery_view(dataset, m_o, split, step=1, threshold=th)
    dv.set(eps=1.5, min_points=5)
    dv.summary()      # {'objects': ..., 'found': ..., 'false_objects': ..., ...}
"""

from __future__ import annotations

import io

import numpy as np

from real_mini.data.dataset import LidarDataset
from real_mini.data.taxonomy import IGNORE, Split
from real_mini.evaluation.discovery import (
    discover_unknowns,
    discovery_recall,
    simulate_annotator,
)
from real_mini.evaluation.evaluate import predict_scan
from real_mini.model.network import RealNet
from real_mini.rendering.plots import discoveries_birdseye
from real_mini.widgets.live import LiveView


class DiscoveryView(LiveView):
    """The widget box; :meth:`set` and the observers drive it from code."""

    CONTROLS = ("scan", "threshold", "eps", "min_points")

    def __init__(self, dataset: LidarDataset, model: RealNet, split: Split, step: int = 1,
                 threshold: float = 0.5, device: str = "cpu") -> None:
        import ipywidgets as w

        super().__init__()
        self.dataset, self.model, self.split, self.step = dataset, model, split, step
        self.device = device
        self._scores: dict[int, np.ndarray] = {}
        self.scan = w.Dropdown(options=[(n, i) for i, n in enumerate(dataset.names())], value=0,
                               description="scan")
        self.threshold = w.FloatSlider(value=threshold, min=0.0, max=1.0, step=0.01,
                                       description="λ_th", continuous_update=False)
        self.eps = w.FloatSlider(value=0.8, min=0.2, max=3.0, step=0.1, description="eps (m)",
                                 continuous_update=False)
        self.min_points = w.IntSlider(value=15, min=2, max=60, description="min_points",
                                      continuous_update=False)
        self.image = w.Image(format="png")
        self.text = w.HTML()
        for name in self.CONTROLS:
            getattr(self, name).observe(self.on_change, names="value")
        controls = w.HBox([w.VBox([self.scan, self.threshold]),
                           w.VBox([self.eps, self.min_points])])
        self.widget = w.VBox([controls, self.text, self.image])
        self.refresh()

    def score(self) -> np.ndarray:
        """M_o's unknown score of every point of the current scan (computed once)."""
        i = self.scan.value
        if i not in self._scores:
            out = predict_scan(self.model, self.dataset[i], "real", self.split.num_old,
                               self.device)
            self._scores[i] = out["score"]
        return self._scores[i]

    def discover(self) -> tuple[list, np.ndarray]:
        """The discovered objects and the annotator's labels for the current controls."""
        scan, score = self.dataset[self.scan.value], self.score()
        objects = discover_unknowns(scan.xyz, score >= self.threshold.value, score,
                                    self.eps.value, self.min_points.value)
        return objects, simulate_annotator(scan, objects, self.split, self.step)

    def summary(self) -> dict:
        """Flagged points, objects, how many the annotator labels, and the novel objects
        still unknown before this step that an object touches (found) or not."""
        scan = self.dataset[self.scan.value]
        objects, labels = self.discover()
        recall = discovery_recall(scan, objects, self.split, known=self.step - 1)
        return {"flagged": int((self.score() >= self.threshold.value).sum()),
                "labelled_objects": sum(bool((labels[o.indices] != IGNORE).any())
                                        for o in objects),
                "labelled_points": int((labels != IGNORE).sum()), **recall}

    def figure(self):
        """The current discovery from above, as a matplotlib figure."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        scan = self.dataset[self.scan.value]
        objects, labels = self.discover()
        fig = Figure(figsize=(7.5, 6.0), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        discoveries_birdseye(ax, scan.xyz, self.score() >= self.threshold.value, objects,
                             [bool((labels[o.indices] != IGNORE).any()) for o in objects])
        cls = self.split.novel[self.step - 1]
        ax.set_title(f"λ_th = {self.threshold.value:.2f}, eps = {self.eps.value:.1f} m, "
                     f"min_points = {self.min_points.value}: pink = flagged, box green = "
                     f"labelled as {cls}", fontsize=9)
        return fig

    def refresh(self) -> None:
        with self._draw_lock:
            s = self.summary()
            buf = io.BytesIO()
            self.figure().savefig(buf, format="png")
            cls = self.split.novel[self.step - 1]
            self.image.value = buf.getvalue()
            self.text.value = (
                f"<b>{s['objects']} objects</b> from {s['flagged']:,} flagged points · "
                f"{s['labelled_objects']} labelled as {cls} ({s['labelled_points']:,} points) · "
                f"novel objects found: {s['found']} of {s['novel_objects']} · false objects "
                f"(mostly old classes): {s['false_objects']}")
            self.renders += 1


def discovery_view(dataset: LidarDataset, model: RealNet, split: Split, **kwargs
                   ) -> DiscoveryView:
    """Build a :class:`DiscoveryView` (display it by leaving it last in a cell)."""
    return DiscoveryView(dataset, model, split, **kwargs)
