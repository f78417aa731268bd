"""Open3D rendering in a child process that owns the one Filament renderer.

Why a process and not the caller's thread:

* Filament is thread-affine: a renderer created in one thread and used from
  another aborts the whole process ("This thread has not been adopted"). A
  Jupyter kernel runs widget callbacks on other threads than the cell that
  made the first figure, so in-process rendering kills the kernel.
* ``OffscreenRenderer.render_to_image`` leaks its read-back buffers (about
  two RGBA frames per call, Open3D issues #3042 / #6791); only ending the
  process gives the memory back.
* A driver that aborts takes only the child with it; the parent reports it and
  falls back to the numpy rasteriser.

So every Open3D render of the process goes through one :class:`RenderServer`:
the child creates its ``OffscreenRenderer`` at the first requested size, serves
requests one at a time on its main thread, and reports its memory with every
image. When the child has grown by :data:`RECYCLE_MB`, the parent ends it and
starts a fresh one of the same canvas size right away (so images stay
bit-identical, and the next request rarely waits for the start). Calls from
any thread are serialised by a lock.

The wire format is pickle frames over the child's stdin/stdout. The child moves
its own stdout away first: Filament prints its engine banner there.
"""

from __future__ import annotations

import atexit
import os
import pickle
import select
import signal
import subprocess
import sys
import tempfile
import threading
import weakref
from pathlib import Path

import numpy as np

from real_mini.errors import RenderError
from real_mini.rendering.camera import Camera

#: restart the child once its memory grew this much past its first image (MB)
RECYCLE_MB = float(os.environ.get("REAL_MINI_RENDER_RECYCLE_MB", "768"))
#: how long one request (or the start of a child) may take, in seconds
TIMEOUT_S = 120.0


# ----------------------------------------------------------------------- child
def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def _render(renderer, canvas, req: dict) -> np.ndarray:
    import open3d as o3d
    from open3d.visualization import rendering

    xyz, rgb, camera = req["xyz"], req["rgb"], req["camera"]
    width, height = req["width"], req["height"]
    cw, ch = canvas
    scene = renderer.scene
    scene.clear_geometry()
    scene.set_background([*(np.asarray(req["background"], dtype=np.float64) / 255.0), 1.0])
    # splats keep their size in *output* pixels when the canvas is resampled
    scale = float(np.sqrt((cw / width) * (ch / height)))
    if len(xyz):
        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(xyz.astype(np.float64))
        pc.colors = o3d.utility.Vector3dVector(rgb.astype(np.float64) / 255.0)
        mat = rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = float(req["point_size"]) * scale
        scene.add_geometry("points", pc, mat)
    near, far = camera.clip_planes(xyz)
    # the requested aspect, not the canvas's: resampling below undoes the stretch
    scene.camera.set_projection(
        float(camera.fov_deg), width / height, near, far, rendering.Camera.FovType.Vertical
    )
    _, up, _ = camera.basis()
    scene.camera.look_at(
        np.asarray(camera.center, np.float32), np.asarray(camera.eye, np.float32),
        up.astype(np.float32),
    )
    img = np.asarray(renderer.render_to_image())[:, :, :3].copy()
    scene.clear_geometry()
    if (cw, ch) != (width, height):
        from PIL import Image

        img = np.asarray(Image.fromarray(img).resize((width, height), Image.Resampling.NEAREST))
    return np.ascontiguousarray(img, dtype=np.uint8)


def main() -> None:
    """Child entry point: ``python -m real_mini.rendering.server WIDTH HEIGHT``."""
    width, height = int(sys.argv[1]), int(sys.argv[2])
    # a notebook's interrupt is for the kernel; the parent ends this process when it must
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the protocol keeps the original stdout; C-level prints go to stderr
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    inp = sys.stdin.buffer
    from open3d.visualization import rendering

    renderer = rendering.OffscreenRenderer(width, height)
    renderer.scene.view.set_post_processing(False)

    def send(msg: dict) -> None:
        pickle.dump(msg, out, protocol=pickle.HIGHEST_PROTOCOL)
        out.flush()

    send({"ready": True, "rss_mb": _rss_mb()})
    while True:
        try:
            req = pickle.load(inp)
        except EOFError:
            break
        try:
            send({"image": _render(renderer, (width, height), req), "rss_mb": _rss_mb()})
        except Exception as exc:  # reported to the parent, which falls back
            send({"error": f"{type(exc).__name__}: {exc}"})
    # Filament's teardown can abort at interpreter exit: leave without it
    renderer.scene.clear_geometry()
    out.flush()
    os._exit(0)


# ---------------------------------------------------------------------- parent
class RenderServer:
    """The parent's handle on the rendering child: start, request, recycle, stop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        me = weakref.ref(self)

        def forget() -> None:
            alive = me()
            if alive is not None:
                alive._forget_after_fork()

        os.register_at_fork(after_in_child=forget)
        self._proc: subprocess.Popen | None = None
        self._ready = False  # the child said it has its renderer
        self._log = None  # the child's stderr, read back when it fails
        self.canvas: tuple[int, int] | None = None  # fixed by the first request
        self.base_rss_mb = 0.0
        self.rss_mb = 0.0  # the child's memory after its last image
        self.started = 0  # children started so far (recycling adds one each time)
        self.renders = 0

    def _forget_after_fork(self) -> None:
        """In a forked process: the parent's child and pipes are not ours; start afresh."""
        self._lock = threading.Lock()
        for f in (getattr(self._proc, "stdin", None), getattr(self._proc, "stdout", None)):
            if f is not None:
                try:
                    f.close()  # this process's copy of the descriptor only
                except OSError:
                    pass
        self._proc, self._ready, self._log = None, False, None

    # -------------------------------------------------------------- lifecycle
    def _spawn(self) -> None:
        assert self.canvas is not None
        if self._log is not None:
            self._log.close()
        self._log = tempfile.TemporaryFile()
        env = dict(os.environ)
        # the child imports this package even when it is not installed
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "real_mini.rendering.server", *map(str, self.canvas)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env,
                start_new_session=True,  # Ctrl-C in a terminal is for the parent
            )
        except OSError as exc:
            raise RenderError(f"could not start the Open3D render process ({exc})") from exc
        self._ready = False
        self.started += 1

    def _await_ready(self) -> None:
        msg = self._receive("starting the Open3D renderer")
        self.base_rss_mb = self.rss_mb = float(msg["rss_mb"])
        self._ready = True

    def stop(self) -> None:
        """End the child (it is started again by the next request)."""
        # a request in flight ends first; at interpreter exit do not wait for ever
        locked = self._lock.acquire(timeout=15)
        try:
            self._end(kill=False)
        finally:
            if locked:
                self._lock.release()

    def _end(self, kill: bool) -> int | None:
        """Close the pipes and reap the child (killed when ``kill``); its exit status."""
        proc, self._proc, self._ready = self._proc, None, False
        if proc is None:
            return None
        try:
            proc.stdin.close()
        except OSError:
            pass
        proc.stdout.close()  # a child blocked writing a reply sees EPIPE and exits
        if not kill:
            try:
                return proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        proc.kill()
        return proc.wait()

    def _fail(self, what: str) -> RenderError:
        """Kill the child (the next request starts a fresh one) and describe why."""
        tail = ""
        if self._log is not None:
            self._log.seek(0)
            lines = self._log.read().decode(errors="replace").strip().splitlines()
            tail = next((ln for ln in reversed(lines) if ln.strip()), "")[:200]
        code = self._end(kill=True)
        if code is not None:
            what = f"{what}: the render process ended with status {code}"
        return RenderError(f"{what}{f' ({tail})' if tail else ''}")

    def _receive(self, what: str) -> dict:
        out = self._proc.stdout
        poll = select.poll()
        poll.register(out, select.POLLIN | select.POLLHUP)
        if not poll.poll(TIMEOUT_S * 1000):
            raise self._fail(f"{what} took more than {TIMEOUT_S:.0f} s")
        try:
            msg = pickle.load(out)
        except (EOFError, pickle.UnpicklingError, OSError, ValueError) as exc:
            raise self._fail(what) from exc
        if "error" in msg:
            raise self._fail(f"{what}: {msg['error']}")
        return msg

    # ---------------------------------------------------------------- request
    def render(self, xyz: np.ndarray, rgb: np.ndarray, camera: Camera, width: int, height: int,
               point_size: float, background) -> np.ndarray:
        """One image from the child; starts (or recycles) it as needed. Thread-safe."""
        req = {"xyz": np.ascontiguousarray(xyz, np.float32), "rgb": rgb, "camera": camera,
               "width": width, "height": height, "point_size": float(point_size),
               "background": tuple(int(v) for v in background)}
        with self._lock:
            if self.canvas is None:
                self.canvas = (width, height)
            if self._proc is None:
                self._spawn()
            try:
                if not self._ready:
                    self._await_ready()
                try:
                    pickle.dump(req, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                    self._proc.stdin.flush()
                except OSError as exc:
                    raise self._fail("sending points to the Open3D renderer") from exc
                msg = self._receive("Open3D rendering")
            except RenderError:
                raise
            except BaseException:
                # interrupted half-way (KeyboardInterrupt): the reply may still come, so
                # this child is out of step with us; the next request starts a fresh one
                self._end(kill=True)
                raise
            self.rss_mb = float(msg["rss_mb"])
            self.renders += 1
            if self.rss_mb - self.base_rss_mb > RECYCLE_MB:
                self.stop()
                self._spawn()  # starts while the caller uses this image
            return msg["image"]


_server: RenderServer | None = None
_server_lock = threading.Lock()


def _new_lock_after_fork() -> None:
    global _server_lock
    _server_lock = threading.Lock()


os.register_at_fork(after_in_child=_new_lock_after_fork)


def server() -> RenderServer:
    """The process-wide :class:`RenderServer` (created on first use, stopped at exit)."""
    global _server
    with _server_lock:
        if _server is None:
            _server = RenderServer()
            atexit.register(_server.stop)
        return _server


if __name__ == "__main__":
    main()
