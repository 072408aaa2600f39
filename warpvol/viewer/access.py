"""Who may use a viewer's server, and which files its page may open.

The server is reachable by every program on the machine (and, with ``--host``, the network), and
every web page the user visits can try to reach it. So, as in Jupyter:

* **A token per server.** ``secrets.token_urlsafe(32)``, made when the viewer is made. The printed
  URL carries it (``?secret=…``); trame's page sends it in wslink's ``hello``, which wslink checks
  before it runs any call or sends any state. trame-server sets an HttpOnly, SameSite=Strict cookie
  on the page that came with the right token, so a reload still connects (trame-server checks the
  cookie's Origin itself).
* **Pages need the token.** The page (``/``, ``/index.html``) is served only to a request with the
  token or that cookie; anything else gets 403 and a line saying which URL to open. The JavaScript
  and CSS files are trame's public files and are served as they are.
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
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlencode, urlsplit

#: The URL query parameter the token travels in: trame's page reads it and sends it in ``hello``.
TOKEN_PARAM = "secret"
#: Paths that serve the page itself (the rest of trame's static files are public code).
PAGE_PATHS = ("/", "/index.html")
_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}
_BYTES_REPR = re.compile(r"""b(['"]).*?(?<!\\)\1""")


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
    """

    host: str = "127.0.0.1"
    allow_origins: tuple[str, ...] = ()
    allow_open: Path | None = None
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
        if path in PAGE_PATHS and not self._cookie_ok(headers.get("Cookie"), port):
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

    def middleware(self, get_port):
        """An aiohttp middleware applying :meth:`check_request` to every request."""
        from aiohttp import web  # noqa: PLC0415  (the viewer extra's web server)

        @web.middleware
        async def warpvol_access(request, handler):
            port = get_port()
            try:
                proved = self.check_request(request.path, request.headers, request.query.get(TOKEN_PARAM), port)
            except AccessDenied as exc:
                return web.Response(status=403, text=f"warpvol viewer: {exc}\n", content_type="text/plain")
            response = await handler(request)
            if (proved or request.path in PAGE_PATHS) and not response.prepared:
                # Not from a cache: a cached page would skip its Set-Cookie and the token check.
                response.headers["Cache-Control"] = "no-store"
                if proved:
                    response.headers.add("Set-Cookie", self.set_cookie_header(port, request.secure))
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
        """What the page says when a scan under the allowed folder fails to load: the reader's first
        line, with any bytes it quotes removed, so no file contents reach the page."""
        rel = full.relative_to(self.allow_open) if self.allow_open else full.name
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        first = _BYTES_REPR.sub("b'…'", first)
        if len(first) > 240:
            first = first[:240] + "…"
        return f"could not open {rel}: {first}"
