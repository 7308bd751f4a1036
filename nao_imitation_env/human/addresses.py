"""UDP addresses given by a user (``HOST:PORT``, ``HOST``), resolved to IPv4 with clear errors.

The MVN stream is IPv4 UDP; hosts are resolved once, up front, so a typo fails before anything
is sent or bound.
"""

from __future__ import annotations

import socket

from nao_imitation_env.errors import NaoImitationError


def resolve_ipv4(host: str, port: int, what: str, *, min_port: int = 1) -> tuple[str, int]:
    """(dotted IPv4 address, port) for ``host``; ``what`` names the address in errors.

    Raises:
        NaoImitationError: a port outside ``min_port..65535`` or a host that does not resolve.
    """
    if not min_port <= port <= 65535:
        raise NaoImitationError(f"{what}: port {port} is outside {min_port}..65535")
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError, ValueError) as exc:
        raise NaoImitationError(f"{what}: cannot resolve host {host!r}: {exc}") from None
    return info[0][4][0], port


def split_host_port(text: str, what: str, *, port_required: bool = True) -> tuple[str, int | None]:
    """``"HOST:PORT"`` -> (HOST, PORT); ``"HOST"`` -> (HOST, None) if the port is optional."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        if port_required or not text:
            raise NaoImitationError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9763")
        return text, None
    if not host or not port_text:
        raise NaoImitationError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9763")
    try:
        return host.strip("[]"), int(port_text)
    except ValueError:
        raise NaoImitationError(f"{what} {text!r}: port {port_text!r} is not a number") from None


def parse_host_port(text: str, what: str = "--to") -> tuple[str, int]:
    """``"HOST:PORT"`` resolved to (IPv4 address, port), port 1..65535."""
    host, port = split_host_port(text, what)
    return resolve_ipv4(host, port, what)
