"""A viewer of the range image the network sees: channel, image width and a column window.

Every change redraws :func:`real_mini.rendering.range_image.range_image_figure` and
the text beside it says how the points share the pixels at that width (points per
pixel, the share of points hidden behind a nearer one in the same pixel)::

    rv = range_view(dataset, geometry)
    rv.set(width=2048, crop=(0.4, 0.6))
    rv.stats()        # {'points_per_pixel': ..., 'hidden_share': ..., ...}
"""

from __future__ import annotations

import io

from real_mini.data.dataset import LidarDataset
from real_mini.rendering.range_image import CHANNELS, pixel_stats, range_image_figure
from real_mini.widgets.live import LiveView

WIDTHS = (256, 512, 1024, 2048)


class RangeImageView(LiveView):
    """The widget box; :meth:`set` and the observers drive it from code."""

    CONTROLS = ("scan", "channel", "width", "crop")

    def __init__(self, dataset: LidarDataset, geometry: dict) -> None:
        import ipywidgets as w

        super().__init__()
        self.dataset, self.geometry = dataset, geometry
        self.scan = w.Dropdown(options=[(n, i) for i, n in enumerate(dataset.names())], value=0,
                               description="scan")
        self.channel = w.Dropdown(options=list(CHANNELS), value="label", description="channel")
        self.width = w.Dropdown(options=list(WIDTHS), value=int(geometry["width"]),
                                description="columns")
        self.crop = w.FloatRangeSlider(value=(0.0, 1.0), min=0.0, max=1.0, step=0.05,
                                       description="window", continuous_update=False)
        self.image = w.Image(format="png")
        self.text = w.HTML()
        for name in self.CONTROLS:
            getattr(self, name).observe(self.on_change, names="value")
        controls = w.HBox([w.VBox([self.scan, self.channel]), w.VBox([self.width, self.crop])])
        self.widget = w.VBox([controls, self.text, self.image])
        self.refresh()

    def stats(self) -> dict:
        """How the current scan's points share the pixels at the current width."""
        return pixel_stats(self.dataset[self.scan.value].xyz, self.geometry, self.width.value)

    def figure(self):
        """The current view as a matplotlib figure."""
        lo, hi = self.crop.value
        crop = None if (lo, hi) == (0.0, 1.0) else (lo, max(hi, lo + 0.01))
        return range_image_figure(self.dataset[self.scan.value], self.dataset.taxonomy,
                                  self.geometry, channels=(self.channel.value,),
                                  width=self.width.value, crop=crop)

    def refresh(self) -> None:
        with self._draw_lock:
            buf = io.BytesIO()
            self.figure().savefig(buf, format="png")
            s = self.stats()
            text = (f"<b>{s['height']} x {s['width']} pixels</b> for {s['points']:,} points: "
                    f"{s['occupied_share']:.0%} of the pixels hold a point, "
                    f"{s['points_per_pixel']:.1f} points per occupied pixel (at most "
                    f"{s['max_points_per_pixel']}), {s['hidden_share']:.0%} of the points "
                    f"hidden behind a nearer one in their pixel")
            self.image.value = buf.getvalue()
            self.text.value = text
            self.renders += 1


def range_view(dataset: LidarDataset, geometry: dict) -> RangeImageView:
    """Build a :class:`RangeImageView` (display it by leaving it last in a cell)."""
    return RangeImageView(dataset, geometry)
