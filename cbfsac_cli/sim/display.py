"""Can PyBullet's GUI open a window here? Asked before a run starts: with no reachable X server, PyBullet prints
"cannot connect to X server" and then hangs instead of failing."""

from __future__ import annotations

import os
import socket
import sys

#: [s] to wait for an X server's socket to accept.
CONNECT_TIMEOUT_S = 1.0


def display_problem(environ: dict[str, str] | None = None) -> str | None:
    """Why no GUI window can open (one line), or None where it can (or where this platform opens windows
    without X: macOS, Windows)."""
    if not sys.platform.startswith("linux"):
        return None
    env = os.environ if environ is None else environ
    display = env.get("DISPLAY", "")
    if not display:
        return "no display: DISPLAY is not set (run without --gui, or under a virtual display: xvfb-run cbfsac ...)"
    address = _x_socket(display)
    if address is None:
        return f"DISPLAY={display!r} is not an X display name like ':0' or 'host:0'"
    if not _accepts(address):
        return f"cannot connect to the X server at DISPLAY={display!r} (is it running, and may this user use it?)"
    return None


def _x_socket(display: str) -> tuple[int, object] | None:
    """(address family, address) of the X server for a DISPLAY value `[host]:number[.screen]`."""
    host, sep, rest = display.rpartition(":")
    if not sep:
        return None
    number = rest.split(".", 1)[0]
    if not number.isdigit():
        return None
    if host in ("", "unix") or host.startswith("/"):
        path = host if host.startswith("/") else f"/tmp/.X11-unix/X{number}"
        return socket.AF_UNIX, path
    return socket.AF_INET, (host, 6000 + int(number))


def _accepts(address: tuple[int, object]) -> bool:
    family, target = address
    try:
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.settimeout(CONNECT_TIMEOUT_S)
            sock.connect(target)
        return True
    except OSError:
        return False
