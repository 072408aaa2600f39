"""Who may use a viewer's server, and which files its page may open.

The server is reachable by every program on the machine (and, with ``--host``, the network), and
every web page the user visits can try to reach it. So, as in Jupyter:

* **A token per server.** ``secrets.token_urlsafe(32)``, made when the viewer is made. The printed
  URL carries it (``?secret=…``); trame's page sends it in wslink's ``hello``, which wslink checks
  before it runs any call or sends any state. trame-server sets an HttpOnly, SameSite=Strict cookie
  on the page that came with the right token, so a reload still connects (trame-server checks the
  cookie's Origin itself).
* **Pages need the token.** Every path but trame's public files (JavaScript, CSS, fonts, images:
  :data:`PUBLIC_SUFFIXES`) and the WebSocket is served only to a request with the token or that
  cookie, whatever its spelling (``/index.html/``, ``//index.html``, ``/./``): anything else gets
  403 and a line saying which URL to open.
* **No framing.** Every reply says ``X-Frame-Options: DENY`` and ``Content-Security-Policy:
  frame-ancestors 'none'``, so another site's page cannot show the viewer in a frame (and trick
  clicks into it); only the origins in ``frame_ancestors`` may (a notebook's, for Jupyter's iframe).
* **Origin and Host are always checked,** whatever the request carries, the token included: a
  request with an ``Origin`` header (every WebSocket a browser opens, every cross-site fetch) must
  come from the server's own page or from an ``--allow-origin``. On a loopback address the ``Host``
  header must be a loopback name, so a DNS-rebinding page (a name of the attacker's resolving to
  127.0.0.1) is refused too.
* **Opening files from the page is off** unless ``allow_open`` names a folder; then only paths that
  resolve (symbolic links followed) inside it, and the page's error messages say nothing of what
  lies outside it and carry no file contents.

Nothing here depends on the volume or the renderer: :class:`Access` is plain data plus checks,
tested on its own (tests/test_viewer_access.py) and in the browser.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import posixpath
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlencode, urlsplit

#: The URL query parameter the token travels in: trame's page reads it and sends it in ``hello``.
TOKEN_PARAM = "secret"
#: Paths that serve the page itself; every path not a public file needs the token as they do.
PAGE_PATHS = ("/", "/index.html")
#: Endings of trame's public files (its JavaScript, CSS, fonts, images), served without the token.
PUBLIC_SUFFIXES = frozenset((".js", ".mjs", ".cjs", ".css", ".map", ".woff", ".woff2", ".ttf", ".eot", ".otf",
                             ".svg", ".png", ".ico", ".gif", ".jpg", ".jpeg", ".webp",
                             ".tpl"))  # .tpl: trame's loading screen
#: Endpoints that prove the token themselves: the WebSocket (wslink's ``hello``), the session URL.
SELF_CHECKED = ("/ws", "/paraview/")
_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}
#: (exception type, what the page says) for a scan that fails to load, first match wins.
PAGE_REASONS = (
    (FileNotFoundError, "a file it needs does not exist"),
    (PermissionError, "the server may not read it"),
    ((IsADirectoryError, NotADirectoryError), "it is not a scan file or a DICOM folder"),
    (MemoryError, "it does not fit in the server's memory (open it as an OME-Zarr pyramid to stream it)"),
    (ImportError, "reading this format needs a package the server lacks"),
)
_OTHER_REASON = "it is not a scan warpvol reads, or it is damaged"


class AccessDenied(PermissionError):
    """A request or a file the viewer refuses; the message is fit for the page."""


def _is_loopback(host: str) -> bool:
    host = host.strip("[]").lower()
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _split_host(host_header: str) -> tuple[str, int | None]:
    """('name', port) of a Host header value; port None when absent or not a number."""
    try:
        u = urlsplit("//" + host_header.strip())
        return (u.hostname or ""), u.port
    except ValueError:
        return "", None


def needs_token(path: str) -> bool:
    """Whether a request for ``path`` must prove the token: every path but a public file's or an
    endpoint in :data:`SELF_CHECKED`, however it is spelled (the static handler maps
    ``/index.html/`` and ``//index.html`` to the page too, so the rule goes by what is public)."""
    raw = unquote(path or "/")
    if raw in SELF_CHECKED:
        return False
    norm = posixpath.normpath("/" + raw.lstrip("/"))
    name = posixpath.basename(norm)
    return raw.endswith("/") or "\\" in raw or posixpath.splitext(name)[1].lower() not in PUBLIC_SUFFIXES


def frame_headers(ancestors: tuple[str, ...] = ()) -> dict:
    """Headers that forbid framing by any page but ``ancestors`` (CSP source expressions)."""
    if not ancestors:
        return {"X-Frame-Options": "DENY", "Content-Security-Policy": "frame-ancestors 'none'"}
    # CSP frame-ancestors supersedes X-Frame-Options in every current browser; DENY would win in old ones
    return {"Content-Security-Policy": "frame-ancestors " + " ".join(ancestors)}


def normalize_origin(origin: str) -> str:
    """``scheme://host[:port]`` in lower case, as browsers send it; ValueError if it is not one."""
    u = urlsplit(origin.strip().rstrip("/").lower())
    if u.scheme not in ("http", "https") or not u.hostname or u.path or u.query:
        raise ValueError(f"an origin looks like 'https://example.org:8443', got {origin!r}")
    return f"{u.scheme}://{u.netloc}"


@dataclass(frozen=True)
class Access:
    """The access rules of one viewer server.

    Args:
        host: The address the server listens on. On a loopback address (the default) requests
            must name a loopback host; elsewhere any name, with the token and Origin checks.
        allow_origins: Extra page origins allowed to connect (``"https://proxy.example:8443"``),
            for a reverse proxy or a notebook server proxy. The server's own origin is always allowed.
        allow_open: Folder the page's "open" box may read scans from; None: the box is off.
        token: The access token; a random one by default (never choose a guessable one).
        frame_ancestors: Pages (CSP sources, e.g. ``"http://localhost:*"``) that may show the viewer
            in a frame, besides the ``allow_origins``; none by default (Jupyter's iframe sets them).
    """

    host: str = "127.0.0.1"
    allow_origins: tuple[str, ...] = ()
    allow_open: Path | None = None
    frame_ancestors: tuple[str, ...] = ()
    token: str = field(default_factory=lambda: secrets.token_urlsafe(32), repr=False)

    def __post_init__(self):
        if not isinstance(self.token, str) or len(self.token) < 16:
            raise ValueError("the viewer's access token must be a string of at least 16 characters")
        object.__setattr__(self, "allow_origins", tuple(normalize_origin(o) for o in self.allow_origins))
        if self.allow_open is not None:
            root = Path(self.allow_open).expanduser()
            if not root.is_dir():
                raise ValueError(f"--allow-open must name an existing folder, got {str(self.allow_open)!r}")
            object.__setattr__(self, "allow_open", root.resolve())

    # -- URLs ------------------------------------------------------------------------------------
    def query(self) -> str:
        return urlencode({TOKEN_PARAM: self.token})

    def url(self, port: int, host: str | None = None, path: str = "/") -> str:
        """The page's URL with the token, e.g. ``http://127.0.0.1:8080/?secret=…``."""
        h = host or self.host
        if h in ("0.0.0.0", "::", ""):  # listening everywhere: the machine's own name works for the user
            h = "127.0.0.1"
        if ":" in h and not h.startswith("["):
            h = f"[{h}]"
        sep = "&" if "?" in path else "?"
        return f"http://{h}:{int(port)}{path}{sep}{self.query()}"

    # -- requests --------------------------------------------------------------------------------
    def cookie_name(self, port: int) -> str:
        return f"warpvol-viewer-{int(port)}"

    def cookie_value(self) -> str:
        """An HMAC of the token: a leaked cookie does not give the token itself."""
        return hmac.new(self.token.encode(), b"warpvol-viewer-page", hashlib.sha256).hexdigest()

    def token_ok(self, value) -> bool:
        return isinstance(value, str) and hmac.compare_digest(value.encode(), self.token.encode())

    def check_host(self, host_header: str | None, port: int) -> None:
        """Refuse a Host header that does not name this server (DNS rebinding) on loopback."""
        name, hport = _split_host(host_header or "")
        if not name:
            raise AccessDenied("request without a Host header")
        if _is_loopback(self.host) and not (_is_loopback(name) and hport == int(port)):
            raise AccessDenied(f"this viewer answers only on loopback addresses (port {port}), not {host_header!r}")

    def check_origin(self, origin: str | None, host_header: str | None) -> None:
        """A request from a web page (it has an Origin) must come from this server's page or an
        allowed origin; requests without one (scripts, page loads) go on to the token check."""
        if origin is None:
            return
        try:
            o = normalize_origin(origin)
        except ValueError:
            raise AccessDenied(f"origin {origin!r} is not allowed") from None
        own = {f"http://{(host_header or '').lower()}", f"https://{(host_header or '').lower()}"}
        if o not in own and o not in self.allow_origins:
            raise AccessDenied(f"origin {origin!r} is not allowed (start the viewer with --allow-origin {o} "
                               "to let that page connect)")

    def check_request(self, path: str, headers, query_token, port: int) -> bool:
        """Check one HTTP request (page, file or WebSocket upgrade); raise AccessDenied.

        Returns whether the request proved the token in its URL (the response then sets the cookie).
        """
        self.check_host(headers.get("Host"), port)
        self.check_origin(headers.get("Origin"), headers.get("Host"))
        if self.token_ok(query_token):
            return True
        if needs_token(path) and not self._cookie_ok(headers.get("Cookie"), port):
            raise AccessDenied("this page needs the viewer's access token: open the URL that `warpvol view` "
                               "(or Viewer.url) printed, which ends in ?secret=…")
        return False

    def _cookie_ok(self, cookie_header: str | None, port: int) -> bool:
        want = self.cookie_name(port)
        for part in (cookie_header or "").split(";"):
            name, eq, value = part.strip().partition("=")
            if eq and name == want:
                return hmac.compare_digest(value.strip().encode(), self.cookie_value().encode())
        return False

    def set_cookie_header(self, port: int, secure: bool = False) -> str:
        return (f"{self.cookie_name(port)}={self.cookie_value()}; Path=/; HttpOnly; SameSite=Strict"
                + ("; Secure" if secure else ""))

    def middleware(self, get_port, get_access=None):
        """An aiohttp middleware applying :meth:`check_request` to every request and the framing
        headers to every reply; ``get_access()``: the rules in force (a viewer may swap them), else
        this object's."""
        from aiohttp import web  # noqa: PLC0415  (the viewer extra's web server)

        @web.middleware
        async def warpvol_access(request, handler):
            acc, port = (get_access() if get_access else self), get_port()
            framing = frame_headers(tuple(dict.fromkeys(acc.allow_origins + acc.frame_ancestors)))
            try:
                proved = acc.check_request(request.path, request.headers, request.query.get(TOKEN_PARAM), port)
            except AccessDenied as exc:
                return web.Response(status=403, text=f"warpvol viewer: {exc}\n", content_type="text/plain",
                                    headers=framing)
            try:
                response = await handler(request)
            except web.HTTPException as exc:  # a redirect or a 404: a reply too
                exc.headers.update(framing)
                raise
            if response.prepared:  # a WebSocket's upgrade has gone out already
                return response
            response.headers.update(framing)
            if proved or needs_token(request.path):
                # Not from a cache: a cached page would skip its Set-Cookie and the token check.
                response.headers["Cache-Control"] = "no-store"
                if proved:
                    response.headers.add("Set-Cookie", acc.set_cookie_header(port, request.secure))
            return response

        return warpvol_access

    # -- files the page may open -----------------------------------------------------------------
    def resolve_open(self, path) -> Path:
        """The file or folder the page asked for, resolved inside ``allow_open``; AccessDenied
        otherwise, with the same words whether or not the path exists."""
        if self.allow_open is None:
            raise AccessDenied("opening files from the page is off; start the viewer with --allow-open FOLDER "
                               "to open scans under FOLDER")
        if not isinstance(path, str) or not path.strip() or "\x00" in path:
            raise AccessDenied("type the path of a scan under the allowed folder")
        p = Path(path.strip()).expanduser()
        full = (p if p.is_absolute() else self.allow_open / p).resolve()  # symbolic links followed
        if full != self.allow_open and self.allow_open not in full.parents:
            raise AccessDenied(f"only scans under {self.allow_open} can be opened from the page")
        return full

    def page_message(self, full: Path, exc: BaseException) -> str:
        """What the page says when a scan under the allowed folder fails to load: its path under
        the folder and what kind of failure, from a fixed list (:data:`PAGE_REASONS`). Readers'
        messages quote the file (a header's ``type:`` value, bytes, DICOM tags), so none of their
        words reach the page; the server logs them (``warpvol.viewer``)."""
        rel = full.relative_to(self.allow_open) if self.allow_open else Path(full.name)
        reason = next((text for kind, text in PAGE_REASONS if isinstance(exc, kind)), _OTHER_REASON)
        return (f"could not open {rel}: {reason} ({type(exc).__name__}); the reader's message is in the "
                "server's log (the terminal running warpvol view)")
