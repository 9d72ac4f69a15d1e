"""Listening and serving: what ``headingctl serve`` does after reading the vehicle.

:func:`bind` opens the listening socket first (so that an address in use, or one that is
not this machine's, is one line before anything starts) and warns when the address is not
a loopback one: the tuner has no authentication, and anyone who can reach the address can
run simulations and designs on this machine. :func:`run` serves the application on that
socket with uvicorn until Ctrl-C. :func:`background` serves one on a free loopback port in a
thread, for tests and benchmarks.
"""

from __future__ import annotations

import ipaddress
import socket
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import uvicorn

from ..errors import HeadingctlError
from ..params import Setup
from ..ranges import Range
from .app import create_app

__all__ = ["PORT", "background", "bind", "is_loopback", "run", "url"]

#: A TCP port (0: any free one, chosen by the system).
PORT = Range("-", ge=0, le=65535, integer=True)


class ServeWarning(UserWarning):
    """The tuner is served beyond this machine."""


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback address (127.0.0.0/8, ::1)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        return False
    return bool(infos) and all(
        ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback for i in infos
    )


def bind(host: str, port: Any) -> socket.socket:
    """A socket listening on ``host``:``port``, or one-line errors naming ``--host``/``--port``.

    Warns (:class:`ServeWarning`) when ``host`` is not a loopback address.
    """
    port = PORT.check("port", port)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as e:
        reason = getattr(e, "strerror", None) or str(e)
        raise HeadingctlError(f"--host {host}: not an address of this machine ({reason})") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError as e:
        sock.close()
        raise HeadingctlError(
            f"--host {host} --port {port}: cannot listen there ({e.strerror or e})"
        ) from None
    if not is_loopback(host):
        warnings.warn(
            ServeWarning(
                f"--host {host}: the tuner is served beyond this machine; anyone who can reach "
                "this address can run simulations and designs on it (there is no authentication)"
            ),
            stacklevel=2,
        )
    return sock


def url(sock: socket.socket) -> str:
    """The page's address on ``sock``."""
    host, port = sock.getsockname()[:2]
    if sock.family == socket.AF_INET6:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def run(setup: Setup, sock: socket.socket, *, announce: bool = True) -> None:
    """Serve the live tuner for ``setup`` on ``sock`` until Ctrl-C (then KeyboardInterrupt)."""
    app = create_app(setup)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on")
    server = uvicorn.Server(config)
    if announce:
        print(
            f"headingctl serve: the live tuner for {setup.source} is at {url(sock)} (the API "
            f"at {url(sock)}docs); Ctrl-C stops it",
            flush=True,
        )
    sys.stdout.flush()
    server.run(sockets=[sock])


@contextmanager
def background(app: Any, *, host: str = "127.0.0.1", timeout: float = 60.0) -> Iterator[str]:
    """Serve ``app`` on a free port of ``host`` in a thread; yield the base URL (no slash).

    The server has started (its start-up run) when the URL is yielded, and is shut down,
    with the design worker, on exit.
    """
    sock = bind(host, 0)
    server = uvicorn.Server(
        uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on")
    )
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [sock]}, daemon=True, name="headingctl-serve"
    )
    thread.start()
    t0 = time.monotonic()
    while not server.started:
        if not thread.is_alive() or time.monotonic() - t0 > timeout:
            sock.close()
            raise RuntimeError("the server did not start")
        time.sleep(0.01)
    try:
        yield url(sock).rstrip("/")
    finally:
        server.should_exit = True
        thread.join(timeout)
        sock.close()
