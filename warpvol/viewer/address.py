"""Where the viewer listens: an address checked before trame is started, its errors naming the
option and the fix; free of trame, for ``warpvol view`` and :meth:`warpvol.Viewer.serve` alike."""

from __future__ import annotations

import errno
import socket

__all__ = ["check_listen", "free_port"]


def check_listen(host: str, port: int = 0, options=("--host", "--port")) -> None:
    """Refuse, with the fix, an address this machine cannot listen on (``[Errno 99]`` alone names
    neither the host nor what to do) or a port that is taken; ValueError naming ``options``."""
    h, p = options
    tunnel = ("listen on 127.0.0.1 (the default) and reach it from another machine through an ssh tunnel "
              "(ssh -L 8080:127.0.0.1:8080 THIS-MACHINE), or --host 0.0.0.0 to listen on every interface")
    try:
        infos = socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"{h} {host!r} is not an address or a name this machine can resolve ({exc}); "
                         f"{tunnel}") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ValueError(f"{p} {port} is in use on {host}; choose another port, or 0 for a free one") from None
            if exc.errno == errno.EACCES:
                raise ValueError(f"{p} {port} needs administrator rights on this machine; use a port above 1023, "
                                 "or 0 for a free one") from None
            if exc.errno == errno.EADDRNOTAVAIL:
                raise ValueError(f"{h} {host} cannot be listened on: it is not an address of this machine "
                                 f"({exc.strerror}); {tunnel}") from None
            raise ValueError(f"cannot listen on {h} {host} {p} {port} ({exc.strerror}); {tunnel}") from None


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]
