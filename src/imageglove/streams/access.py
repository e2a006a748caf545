"""Who may talk to the WebSocket and the live view: Host and Origin checks, and the warning
for a server that listens beyond this computer.

Both servers listen on 127.0.0.1 by default, but a loopback address alone keeps out only
other computers. Any web page the user has open runs in a browser on this computer and can
reach 127.0.0.1, so each request is also checked for where it comes from:

- **Host** (DNS rebinding: a page of ``evil.example`` whose name then resolves to
  127.0.0.1 is same-origin with our server as far as the browser knows, but its requests
  say ``Host: evil.example:PORT``). Allowed: ``localhost``, ``127.0.0.1``, ``[::1]``, the
  bound address, and, on a wildcard binding (``0.0.0.0``, ``::``), any IP address and this
  computer's own name, always with the server's port. A rebinding page needs a DNS name, so
  an address literal is never one.
- **Origin** (a page on another origin, including another port of 127.0.0.1, opening our
  WebSocket or sending us a request): a browser always sends it on a WebSocket handshake and
  on cross-origin requests. Allowed: none at all (a program, not a browser), or an
  ``http(s)`` origin whose host passes the Host check and whose port is the server's own
  (or one of the ports named as also ours), or an origin named exactly in
  ``allow_origins``. ``null`` (a sandboxed frame or a ``file://`` page) is refused unless
  named: any site can make a sandboxed frame, so allowing ``null`` would let every site in.
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
from collections.abc import Collection
from urllib.parse import urlsplit

LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
_WILDCARDS = frozenset({"", "0.0.0.0", "::"})

#: Default cap on simultaneous connections per server (``--max-clients``).
MAX_CLIENTS = 32
#: Seconds a client has to finish its request (HTTP) or its opening handshake (WebSocket).
HANDSHAKE_TIMEOUT_S = 5.0
#: Seconds a connection may sit with nothing moving before it is closed: an HTTP
#: connection waiting for its next request, a write to a browser that stopped reading, a
#: WebSocket whose client answers no ping.
IDLE_TIMEOUT_S = 10.0
#: Listen backlog of both servers: connections the kernel queues before we accept them.
LISTEN_BACKLOG = 128


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` serves this computer only."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _split_host(value: str) -> tuple[str, int | None] | None:
    """``"name:port"``, ``"[v6]:port"`` or ``"name"`` -> (lower-case name, port or None);
    None when it does not parse."""
    value = value.strip().lower()
    if not value:
        return None
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        name, rest = value[1:end], value[end + 1 :]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else None
    else:
        name, sep, port_text_ = value.rpartition(":")
        if not sep:
            name, port_text_ = value, ""
        elif ":" in name:  # a bare IPv6 address is not a valid Host
            return None
        port_text = port_text_ if sep else None
    if port_text is not None:
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            return None
        return name, int(port_text)
    return name, None


class AccessPolicy:
    """The Host and Origin rules of one server (see the module's docstring).

    Parameters
    ----------
    bound_host : the address the server listens on (``--host``)
    port : the port it listens on
    also_ports : ports whose pages count as our own origin too
    allow_origins : origins allowed besides our own, exactly as a browser sends them
        (``"http://localhost:3000"``, ``"null"``)
    """

    def __init__(
        self,
        bound_host: str,
        port: int,
        *,
        also_ports: Collection[int] = (),
        allow_origins: Collection[str] = (),
    ) -> None:
        self.bound_host = bound_host.strip("[]").lower()
        self.port = int(port)
        self.ports = frozenset({self.port, *(int(p) for p in also_ports)})
        self.allow_origins = frozenset(o.rstrip("/").lower() for o in allow_origins)
        names = set(LOOPBACK_NAMES)
        self.wildcard = self.bound_host in _WILDCARDS
        if self.wildcard:
            with contextlib.suppress(OSError):
                hostname = socket.gethostname().lower()
                names |= {hostname, f"{hostname}.local"}
        else:
            names.add(self.bound_host)
        self.names = frozenset(names)

    def _name_ok(self, name: str) -> bool:
        if name in self.names:
            return True
        if self.wildcard:
            try:
                ipaddress.ip_address(name)
            except ValueError:
                return False
            return True
        return False

    def host_ok(self, header: str | None) -> bool:
        """Whether a request's ``Host`` header names this server (a missing one: no)."""
        if header is None:
            return False
        parsed = _split_host(header)
        if parsed is None:
            return False
        name, port = parsed
        return self._name_ok(name) and (port if port is not None else 80) == self.port

    def origin_ok(self, origin: str | None) -> bool:
        """Whether a request's ``Origin`` header is allowed (absent: yes, not a browser)."""
        if origin is None:
            return True
        origin = origin.strip().rstrip("/").lower()
        if origin in self.allow_origins:
            return True
        try:
            parts = urlsplit(origin)
            port = parts.port
        except ValueError:
            return False
        if parts.scheme not in ("http", "https") or not parts.hostname:
            return False
        if parts.path or parts.query or parts.fragment or parts.username is not None:
            return False
        if port is None:
            port = 443 if parts.scheme == "https" else 80
        return self._name_ok(parts.hostname) and port in self.ports


def exposure_warning(host: str, services: dict[str, int]) -> str | None:
    """The one warning line for a server bound beyond loopback; None on loopback.

    ``services`` names what listens and on which port, e.g. ``{"live view": 8000}``; the
    live view also shows the camera image.
    """
    if is_loopback(host) or not services:
        return None
    where = ", ".join(f"{name} on port {port}" for name, port in services.items())
    who = (
        "anyone on any network this computer is on"
        if host.strip("[]") in _WILDCARDS
        else f"anyone who can reach {host}"
    )
    what = "the pose stream and the camera image" if "live view" in services else "the pose"
    return (
        f"imageglove: warning: --host {host}: {who} can now read {what}, with no password "
        f"({where}); --host 127.0.0.1 keeps it to this computer"
    )
