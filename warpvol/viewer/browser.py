"""Opening the viewer's URL in a browser without putting its token on a command line.

``webbrowser.open(url)`` starts the browser with the URL as an argument, and every local user can
read a running process's arguments (``/proc/PID/cmdline``, ``ps``). As Jupyter does, the viewer
writes a small HTML file that only its owner can read (mode 0600, in a folder of mode 0700) and
that sends the browser on to the URL; the browser is opened on that file, whose name says
nothing. The file is removed when the viewer stops or the process ends.
"""

from __future__ import annotations

import atexit
import html
import json
import os
import shutil
import tempfile
import webbrowser
from pathlib import Path

_made: list[Path] = []  # folders to remove at exit


def redirect_file(url: str) -> Path:
    """A new HTML file, readable by its owner only, that redirects to ``url``."""
    folder = Path(tempfile.mkdtemp(prefix="warpvol-viewer-"))  # mode 0700
    _made.append(folder)
    path = folder / "open.html"
    page = ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<meta http-equiv=\"refresh\" content=\"0;url={html.escape(url, quote=True)}\">"
            "<title>warpvol viewer</title></head>\n"
            f"<body><script>window.location.replace({json.dumps(url)});</script>"
            f"<p>Opening the viewer: <a href=\"{html.escape(url, quote=True)}\">this link</a>.</p></body></html>\n")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # never readable by others, not even briefly
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(page)
    return path


def open_browser(url: str, opener=None) -> Path:
    """Open ``url`` in a browser through :func:`redirect_file`; returns the file. ``opener``
    (``webbrowser.open`` by default) gets the file's ``file://`` URI, never ``url``."""
    path = redirect_file(url)
    (opener or webbrowser.open)(path.as_uri())
    return path


def remove(path: Path | None) -> None:
    """Remove a redirect file and its folder (the browser has long since read it)."""
    if path is not None and path.parent in _made:
        _made.remove(path.parent)
        shutil.rmtree(path.parent, ignore_errors=True)


@atexit.register
def _cleanup() -> None:
    for folder in list(_made):
        shutil.rmtree(folder, ignore_errors=True)
    _made.clear()
