"""Starting the viser web server on the address the user asked for, or saying why not.

viser, asked for a port that is taken, quietly moves on to the next free one. That is right when
no port was asked for (``hl view`` starts at 8080), and wrong when one was: ``--port P`` either
serves on P or fails with one line. The port is probed with a bind first (the error the user sees)
and the port viser got is checked afterwards (a race with another program).
"""

from __future__ import annotations

import contextlib
import errno
import io
import socket

from ..errors import InputError

DEFAULT_PORT = 8080


def check_bindable(host: str, port: int) -> None:
    """Raise :class:`InputError` unless a TCP server could listen on ``host:port`` right now (0: any port)."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise InputError(f"--host {host}: not a host name or address this machine knows ({exc})") from None
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
        try:
            probe.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise InputError(f"port {port} on {host} is already in use (another hl view?); "
                                 f"choose another with --port") from None
            if exc.errno == errno.EADDRNOTAVAIL:
                raise InputError(f"--host {host}: not an address of this machine") from None
            if exc.errno == errno.EACCES:
                raise InputError(f"port {port}: permission denied (ports below 1024 need root)") from None
            raise InputError(f"cannot listen on {host}:{port} ({exc.strerror})") from None


def start_server(host: str = "127.0.0.1", port: int | None = None):
    """A running ``viser.ViserServer`` on ``host``; on ``port`` exactly, or from 8080 up when None.

    viser's own banner is kept off the terminal and out of notebooks (``hl view`` prints its URL itself).
    """
    import viser

    strict = port is not None
    port = DEFAULT_PORT if port is None else port
    if strict:
        if not 0 < port < 65536:
            raise InputError(f"--port {port}: must lie in 1..65535")
        check_bindable(host, port)
    else:
        check_bindable(host, 0)  # still reject a host that cannot be bound at all
    with _quiet():
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if strict and server.get_port() != port:
        stop_server(server)
        raise InputError(f"port {port} on {host} was taken just now by another program; choose another with --port")
    return server


def stop_server(server) -> None:
    """Stop ``server`` without viser's goodbye line."""
    with _quiet():
        server.stop()


@contextlib.contextmanager
def _quiet():
    """No viser banner: stdout redirected, and rich's console muted (in a notebook rich shows its
    panels through IPython's display, which no stdout redirection catches)."""
    try:
        import rich
    except ImportError:
        console = None
    else:
        console = rich.get_console()
        was_quiet, console.quiet = console.quiet, True
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        if console is not None:
            console.quiet = was_quiet
