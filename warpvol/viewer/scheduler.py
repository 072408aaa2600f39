"""trame-rca's scheduler: frames rendered off the event loop, newest state only, coarse then fine.

:class:`FrameScheduler` renders in one worker thread so events keep arriving meanwhile, and
coalesces requests (a frame in flight is never followed by a queue, only by the newest state):
coarse frames while the user moves, a still frame at the pixel cap once things rest, then the
widget's full resolution. While nothing is asked for it builds the session's other kernel variants.
"""

from __future__ import annotations

import asyncio
import logging
from concurrent.futures import ThreadPoolExecutor

from .session import SETTLE_S, Session

log = logging.getLogger("warpvol.viewer")


class FrameScheduler:
    """trame-rca's scheduler protocol: renders on request, newest state only, coarse then fine.

    ``on_frame(timings)`` and ``on_error(exc)`` run on the event loop after each frame / failure;
    ``on_compiling(what)`` before a frame whose kernel is not built yet (``"maximum (first use)"``:
    the page keeps its last frame and says so) or that waits for a kernel being built ahead
    (``"isosurface, shaded (building ahead)"``), ``on_compiling("")`` after it. While nothing is
    asked for, the kernels a viewer is likely to need are compiled one at a time
    (:meth:`Session.warm_up_one`, warpvol/viewer/kernels.py), so a later change of blending,
    shading or crop does not stall; ``on_samples(n)`` gets the samples-per-ray readout once per view.
    """

    def __init__(self, session: Session, *, on_frame=None, on_error=None, on_samples=None, on_compiling=None,
                 settle_s: float = SETTLE_S):
        self._rca = session
        self._push = None
        self.on_frame, self.on_error, self.on_samples = on_frame, on_error, on_samples
        self.on_compiling = on_compiling  # on_compiling("what") before a frame that compiles, ("") after
        self.settle_s = settle_s
        self.target_fps = 60.0
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="warpvol-render")
        self._event: asyncio.Event | None = None
        self._task = None
        self._still_timer = None
        self._still_version = None  # Session.version of the last frame at rest that was pushed
        self._full_version = None  # ... and of the last one at the widget's full resolution
        self._warming = ""  # what the render thread is building ahead of use, "" when not
        self._waited = False
        self._samples_version = None  # Session.version of the last samples-per-ray readout
        self._no_warm_up = False
        self.frames_rendered = 0

    @property
    def rca(self) -> Session:
        return self._rca

    def set_push_callback(self, callback) -> None:
        self._push = callback

    def schedule_render(self) -> None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            try:  # a loop set for this thread but not running yet: the server's, which will run the task
                loop = asyncio.get_event_loop()
            except RuntimeError:
                return  # no loop at all (a handler called from a script): no page to draw for yet
        if self._event is None:
            self._event = asyncio.Event()
        self._event.set()
        if self._warming and not self._waited and self.on_compiling:
            self._waited = True
            self.on_compiling(f"{self._warming} (building ahead)")  # the frame waits for that build
        if self._task is None or self._task.done():
            self._task = loop.create_task(self._run())

    async def _run(self):
        loop = asyncio.get_running_loop()
        while True:
            if not self._event.is_set() and self._warm_pending():
                # a request now waits for this build: schedule_render says which
                self._warming = getattr(self._rca, "warm_up_next", lambda: "")() or "a kernel"
                try:
                    await loop.run_in_executor(self._executor, self._rca.warm_up_one)  # idle: compile ahead
                finally:
                    self._warming = ""
                    if self._waited and self.on_compiling:
                        self._waited = False
                        self.on_compiling("")
                await self._readout(loop)  # a readout that waited for its counter kernel
                continue
            await self._event.wait()
            self._event.clear()  # requests made while this frame renders coalesce into one
            version = getattr(self._rca, "version", None)
            quality = "interactive" if self._rca.interactive() else "still"
            if quality == "still" and version is not None and version == self._still_version:
                if version == self._full_version or not self._refines():
                    continue  # that exact view is already on screen at full quality
                quality = "full"  # the still frame was at the pixel cap: now the widget's resolution
            compiling = self._needs_compile(quality)
            if compiling and self.on_compiling:
                self.on_compiling(f"{compiling} (first use)")
            try:
                content, meta = await loop.run_in_executor(self._executor, self._rca.frame, quality)
            except Exception as exc:  # noqa: BLE001  (a bad frame must not end the loop)
                if self.on_error:
                    self.on_error(exc)
                continue
            finally:
                if compiling and self.on_compiling:
                    self.on_compiling("")
            self.frames_rendered += 1
            if quality != "interactive":
                self._still_version = version
            if quality == "full" or (quality == "still" and not self._refines()):
                self._full_version = version
            if self._push:
                self._push(content, meta)
            if self.on_frame:
                self.on_frame(dict(self._rca.timings))
            if quality == "interactive":
                self._arm_still(loop)
                continue
            await self._readout(loop)
            if quality == "still" and self._refines():
                self._event.set()  # then the same view at full resolution, unless something changes first
            if quality != "interactive" and getattr(self._rca, "refining", lambda: False)():
                self._event.set()  # a streamed volume's bricks are arriving: draw the view again

    async def _readout(self, loop) -> None:
        """The samples-per-ray readout, once per view at rest; None from the session: its counter
        kernel is not built yet (it is built next while idle, and the readout follows)."""
        version = getattr(self._rca, "version", None)
        if not self.on_samples or self._event.is_set() or self._rca.interactive() or \
                (version is not None and version == self._samples_version):
            return
        try:
            n = await loop.run_in_executor(self._executor, self._rca.samples_per_ray)
        except Exception:  # noqa: BLE001  (a readout, never worth an error)
            n = None
            self._samples_version = version  # not again for this view
        if n is not None:
            self._samples_version = version
            self.on_samples(n)

    def _refines(self) -> bool:
        return bool(getattr(self._rca, "refines", lambda: False)())

    def _needs_compile(self, quality) -> str:
        fn = getattr(self._rca, "needs_compile", None)
        return fn(quality) if fn else ""

    def _warm_pending(self) -> bool:
        fn = getattr(self._rca, "warm_up_pending", None)
        if fn is None or self._no_warm_up:
            return False
        try:
            return bool(not self._rca.interactive() and fn())
        except Exception:  # noqa: BLE001  (building ahead must never stop the frames)
            log.exception("building kernels ahead of use stopped")
            self._no_warm_up = True
            return False

    def _arm_still(self, loop):
        if self._still_timer is not None:
            self._still_timer.cancel()
        self._still_timer = loop.call_later(self.settle_s, self._maybe_still, loop)

    def _maybe_still(self, loop):
        self._still_timer = None
        if self._rca.interactive():
            self._arm_still(loop)
        else:
            self._event.set()

    def reset(self) -> None:
        """Nothing to reset for image frames."""

    async def close(self):
        if self._task is not None:
            self._task.cancel()
        self._executor.shutdown(wait=False)
