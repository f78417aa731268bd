"""What every widget of the course shares: a picture that follows its controls without
ever blocking or killing the kernel.

A person's slider moves arrive as widget messages, on whichever thread the
kernel handles them (ipykernel 7 uses subshell threads), and a drag sends many
values. The observers therefore only wake one drawing thread, which draws the
*latest* state of every control and then looks again: stale values are
dropped, not queued, and the kernel's message handler never blocks. A failure
there is shown in the widget's text, never raised into the kernel.

A subclass builds its controls, lists their attribute names in ``CONTROLS``,
observes them with :meth:`LiveView.on_change`, sets ``self.text`` (an
``ipywidgets.HTML``) and ``self.widget`` (the box to display), and implements
:meth:`LiveView.refresh`. :meth:`LiveView.set` then drives it from code, which
is how notebooks run headless under nbval.
"""

from __future__ import annotations

import base64
import html
import io
import os
import threading

import numpy as np

#: seconds the drawing thread waits for a new control value before it ends
IDLE_EXIT_S = 60.0
#: set in the environment of a kernel whose notebook becomes a static page (the course
#: site): each view is then displayed with its static HTML too
STATIC_PAGE = "REAL_MINI_STATIC_PAGE"


def swatches_html(legend: list) -> str:
    """(name, rgb) pairs as inline colour swatches with their names."""
    return " &nbsp; ".join(
        f"<span style='white-space:nowrap'><span style='display:inline-block;width:12px;"
        f"height:12px;background:rgb({int(r)},{int(g)},{int(b)})'></span> "
        f"{html.escape(str(name))}</span>" for name, (r, g, b) in legend)


def fallback_note(backend_name: str | None) -> str:
    """A red line when the process-wide renderer fell back from Open3D (else empty)."""
    from real_mini.rendering.renderer import fallback_reason

    if backend_name is not None or not fallback_reason():
        return ""
    return (f"<br><span style='color:#b00020'>Open3D could not render "
            f"({html.escape(fallback_reason())}); showing the numpy fallback</span>")


def png_bytes(image: np.ndarray) -> bytes:
    """Encode an (H, W, 3) uint8 image as PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    return buf.getvalue()


class LiveView:
    CONTROLS: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.renders = 0
        self.error: str | None = None  # the last failure of a drawing-thread render
        self._busy = False  # set() changes several controls: observers wait for it
        self._draw_lock = threading.RLock()  # one refresh at a time, from any thread
        self._wake = threading.Condition()
        self._dirty = False
        self._drawing = False
        self._thread: threading.Thread | None = None

    def refresh(self) -> None:
        """Draw the current state of the controls (synchronously)."""
        raise NotImplementedError

    def on_change(self, change: dict | None = None) -> None:
        """Observer of every control: ask the drawing thread for a new frame."""
        if self._busy:
            return
        with self._wake:
            self._dirty = True
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._draw_loop, daemon=True,
                                                name=f"real-mini {type(self).__name__}")
                self._thread.start()
            self._wake.notify()

    def _draw_loop(self) -> None:
        while True:
            with self._wake:
                while not self._dirty:
                    self._drawing = False
                    self._wake.notify_all()  # wake wait()
                    # idle for a while: end, so a replaced widget can be freed
                    if not self._wake.wait(timeout=IDLE_EXIT_S) and not self._dirty:
                        self._thread = None
                        return
                self._dirty, self._drawing = False, True
            try:
                self._draw_or_say()
            finally:
                with self._wake:
                    self._drawing = False

    def _draw_or_say(self) -> None:
        """One frame; a failure becomes the widget's text (a dead kernel loses the session)."""
        with self._draw_lock:
            try:
                self.refresh()
                self.error = None
            except Exception as exc:
                self.error = f"{type(exc).__name__}: {exc}"
                try:
                    self.text.value = (f"<span style='color:#b00020'><b>could not draw this "
                                       f"view</b>: {html.escape(self.error)}</span>")
                except Exception:  # the widget itself is gone (its comm closed)
                    pass

    def wait(self, timeout: float = 60.0) -> bool:
        """Block until the drawing thread has shown the latest state (True) or time ran out."""
        with self._wake:
            return self._wake.wait_for(lambda: not self._dirty and not self._drawing, timeout)

    def set(self, **values) -> LiveView:
        """Set several controls at once (one re-render), e.g. ``set(threshold=0.4)``."""
        bad = sorted(set(values) - set(self.CONTROLS))
        if bad:
            raise ValueError(f"unknown controls {bad}; use {', '.join(self.CONTROLS)}")
        self._busy = True
        try:
            for k, v in values.items():
                getattr(self, k).value = v
        finally:
            self._busy = False
            self.refresh()  # also when a value was refused: what did change is drawn
        return self

    def _ipython_display_(self) -> None:
        from IPython.display import display

        if os.environ.get(STATIC_PAGE):
            display(self.static_bundle(), raw=True)
        else:
            display(self.widget)

    def static_bundle(self) -> dict:
        """The widget's display data plus its current state as static HTML, which nbconvert
        shows where no widget state is saved (a page without a kernel)."""
        bundle = self.widget._repr_mimebundle_()
        bundle["text/html"] = static_html(self.widget)
        return bundle


def static_html(widget) -> str:
    """What a widget tree shows now, as HTML: its pictures, its texts and every control's
    value (a page without a kernel cannot move them)."""
    import ipywidgets as w

    if isinstance(widget, w.Box):
        direction = "row" if isinstance(widget, w.HBox) else "column"
        inner = "".join(static_html(c) for c in widget.children)
        return f"<div style='display:flex;flex-direction:{direction};gap:4px'>{inner}</div>"
    if isinstance(widget, w.Image):
        if not widget.value:
            return ""
        width = f" width='{widget.width}'" if widget.width else ""
        data = base64.b64encode(widget.value).decode()
        return f"<img src='data:image/{widget.format};base64,{data}'{width}>"
    if isinstance(widget, w.HTML):
        return f"<div>{widget.value}</div>"
    if isinstance(widget, w.ValueWidget):
        name = html.escape(widget.description or type(widget).__name__)
        return f"<span style='color:#555'>{name}: <b>{html.escape(str(widget.value))}</b></span>"
    return ""
