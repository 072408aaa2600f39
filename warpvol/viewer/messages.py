"""trame-rca's messages from the page, checked before they reach the session.

trame-rca hands the size and mouse events a page sends straight to the "window" (``int(nan)``
raises, a NaN pixel ratio poisons every later event, a 40000² size allocates gigabytes).
:class:`CheckedViewAdapter` checks each message on its own and drops a bad one (logged, nothing
changed), so one bad message never breaks the view for anyone, the sender included.

The other way, :func:`short_rpc_errors` keeps server tracebacks out of wslink's error replies.
"""

from __future__ import annotations

import logging
import math

from trame_rca.utils import RcaViewAdapter

from .sizes import MAX_EDGE, MAX_SIZE_RANGE, check_max_size  # noqa: F401  (this module's names too)

log = logging.getLogger("warpvol.viewer")

#: Largest device-pixel ratio accepted from a page.
MAX_PIXEL_RATIO = 8.0
#: The events trame-rca's page sends (vtk-js names); anything else is dropped.
EVENT_TYPES = frozenset(
    [f"{b}Button{a}" for b in ("Left", "Middle", "Right") for a in ("Press", "Release")]
    + ["MouseMove", "MouseWheel", "StartMouseWheel", "EndMouseWheel", "StartInteractionEvent",
       "EndInteractionEvent", "MouseEnter", "MouseLeave", "KeyPress", "KeyDown", "KeyUp"]
)


class BadMessage(ValueError):
    """A message from a page that is dropped."""


def _number(name, value, lo, hi) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadMessage(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise BadMessage(f"{name} must lie in [{lo:g}, {hi:g}], got {value!r}")
    return v


def check_size(size) -> dict:
    """trame-rca's ``{"w", "h", "p"}`` resize message with the edges clamped to [10, MAX_EDGE]."""
    if not isinstance(size, dict):
        raise BadMessage(f"a resize message is a dict, got {type(size).__name__}")
    w = _number("width", size.get("w", 300), -math.inf, math.inf)
    h = _number("height", size.get("h", 300), -math.inf, math.inf)
    p = _number("pixel ratio", size.get("p", 1), 0.1, MAX_PIXEL_RATIO)
    if w <= 0 or h <= 0:
        raise BadMessage(f"a resize must be at least 1×1, got {size.get('w')!r}×{size.get('h')!r}")
    return {"w": int(min(max(w, 10), MAX_EDGE)), "h": int(min(max(h, 10), MAX_EDGE)), "p": p}


def check_event(event) -> dict:
    """A mouse event with a known type and finite coordinates (a copy: the adapter rescales it)."""
    if not isinstance(event, dict):
        raise BadMessage(f"an interaction event is a dict, got {type(event).__name__}")
    kind = event.get("type")
    if kind not in EVENT_TYPES:
        raise BadMessage(f"unknown interaction event type {kind!r}")
    out = dict(event)
    for key in ("x", "y"):
        if key in out:
            out[key] = _number(f"event {key}", out[key], -4 * MAX_EDGE, 4 * MAX_EDGE)
    if "spinY" in out:
        out["spinY"] = _number("wheel spin", out["spinY"], -1e6, 1e6)
    return out


class CheckedViewAdapter(RcaViewAdapter):
    """trame-rca's adapter with every message from a page checked first; bad ones are dropped."""

    def update_size(self, origin, size):
        size = _checked(check_size, size, "resize")
        if size is not None:
            super().update_size(origin, size)

    def on_interaction(self, origin, event):
        event = _checked(check_event, event, "interaction event")
        if event is None:
            return
        try:
            super().on_interaction(origin, event)
        except ValueError as exc:  # the session refused it (e.g. a zoom past the limits): nothing changed
            log.warning("interaction event dropped: %s", exc)


def _checked(check, message, what: str):
    """``check(message)``, or None (logged as ``what`` dropped) when ``check`` refuses it."""
    try:
        return check(message)
    except BadMessage as exc:
        log.warning("%s dropped: %s", what, exc)
        return None


def short_rpc_errors(wslink_server) -> None:
    """Make wslink's replies to a call that raised say only that it failed, and which call.

    wslink sends the exception's repr and the whole traceback to the page (paths, code, values
    from files); here the reply keeps its code and a short message, and the traceback goes to the
    ``warpvol.viewer`` logger on the server. Called when trame binds its web server."""
    from wslink.protocol import EXCEPTION_ERROR  # noqa: PLC0415

    handlers = getattr(wslink_server, "_ws_handlers", None)
    if not handlers:  # wslink changed: refuse to serve rather than leak tracebacks
        raise RuntimeError("warpvol's viewer cannot find wslink's WebSocket handlers to keep tracebacks out of "
                           "its replies (wslink 2.x has them: `pip install 'wslink>=2,<3'`)")
    for handler in handlers:
        send = handler.sendWrappedError

        async def short_error(rpcid, code, message, data=None, client_id=None, _send=send):
            if code == EXCEPTION_ERROR:
                info = data if isinstance(data, dict) else {}
                method = str(info.get("method", "?"))[:80]
                log.error("the page's call %s failed: %s\n%s", method, info.get("exception", ""),
                          info.get("trace", ""))
                message, data = f"the server could not run {method}; its log has the reason", None
            return await _send(rpcid, code, message, data, client_id=client_id)

        handler.sendWrappedError = short_error
