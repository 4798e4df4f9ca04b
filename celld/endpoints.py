"""Zenoh endpoints: which ones celld may listen on and connect to.

An endpoint is ``PROTO/LOCATOR[?METADATA][#CONFIG]``; for the IP protocols (``tcp``,
``udp``, ``tls``, ``quic``, ``ws``) the locator is ``HOST:PORT`` with an IPv6 host in
brackets (``tcp/[::1]:7447``). Protocol names are compared in any case, so ``TCP/0:7447``
is refused as every interface; a listen endpoint must then write them in lower case
(Zenoh 1.10 refuses ``TCP/...`` with "Unicast not supported for TCP protocol").

A listen endpoint binds a socket, so its host is read the way the resolver would read
it and must be one address on this machine that only this machine can reach:

- a loopback address (``127.0.0.0/8``, ``::1``, ``::ffff:127.x.y.z``) or ``localhost``;
- or an address listed in ``allow`` (the cell file's ``[zenoh] allow_listen``: the
  cell network's own interface address, for a multi-machine cell).

Refused, with the reason:

- the unspecified address in any spelling (``0.0.0.0``, ``0``, ``0x0``, ``00.0.0.0``,
  ``[::]``, ``[0::0]``, ``[::ffff:0.0.0.0]``, an empty host, ``*``): it listens on every
  interface, whatever ``allow`` says;
- other non-standard IPv4 spellings that ``inet_aton`` (and so the resolver Zenoh falls
  back to) accepts: ``127.1``, ``0x7f.0.0.1``, ``017700000001``; write the address the
  standard way, so that the log shows what is bound;
- host names other than ``localhost``: a name resolves at start-up, possibly to every
  interface or to an address that changes;
- protocols other than the IP ones and ``unixsock-stream`` (a local socket file).

What Zenoh 1.10.2 binds, measured in a private network namespace: ``tcp/0``, ``tcp/0x0``,
``tcp/00.0.0.0``, ``tcp/0.0``, ``tcp/000`` and ``tcp/0.0.0`` bind ``0.0.0.0``;
``tcp/[0::0]`` and ``tcp/[::0.0.0.0]`` bind ``[::]``; ``tcp/[::ffff:0.0.0.0]`` binds the
mapped unspecified address (every IPv4 interface); ``tcp/127.1``, ``tcp/2130706433`` and
``tcp/0x7f.1`` bind ``127.0.0.1``; ``tcp/*`` and ``tcp/`` fail to resolve.

Connect endpoints only need the ``PROTO/LOCATOR`` form: connecting binds nothing.

:func:`viewer_url_problem` holds a Rerun viewer URL (``[rerun].connect``) to the same
loopback rule, parsing the URL rather than matching a prefix (a prefix match accepts
``rerun+http://127.0.0.1:9876@elsewhere.example/proxy``, whose host is not loopback).
"""

from __future__ import annotations

import ipaddress
import re
import socket
from collections.abc import Iterable
from urllib.parse import urlsplit

__all__ = ["IP_PROTOCOLS", "LOCAL_PROTOCOLS", "allow_problem", "endpoint_problem",
           "listen_address", "viewer_url_problem"]

#: Protocols whose locator is ``HOST:PORT`` (compared case-insensitively).
IP_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})

#: Protocols that listen on this machine only (a socket file).
LOCAL_PROTOCOLS = frozenset({"unixsock-stream"})

_EXAMPLE = "tcp/127.0.0.1:7447"
_BRACKETED = re.compile(r"^\[(?P<host>[^\[\]]*)\]:(?P<port>[^:]*)$")
_PLAIN = re.compile(r"^(?P<host>[^:\[\]]*):(?P<port>[^:]*)$")
_INET_ATON_CHARS = frozenset("0123456789abcdefxABCDEFX.")

Address = ipaddress.IPv4Address | ipaddress.IPv6Address


def _split(endpoint: object) -> tuple[str, str] | None:
    if not isinstance(endpoint, str) or "/" not in endpoint:
        return None
    proto, _, locator = endpoint.partition("/")
    locator = re.split(r"[?#]", locator, maxsplit=1)[0]
    if not proto or not locator:
        return None
    return proto.lower(), locator


def _host_port(locator: str) -> tuple[str, str, bool] | str:
    """``(host, port, bracketed)``, or why the locator is not ``HOST:PORT``."""
    m = _BRACKETED.match(locator) or _PLAIN.match(locator)
    if m is None:
        if locator.count(":") > 1 and "[" not in locator:
            return "an IPv6 address goes in brackets, e.g. tcp/[::1]:7447"
        return "expected HOST:PORT"
    port = m["port"]
    if not (port.isascii() and port.isdigit() and int(port) <= 65535):
        return f"expected a port number 0..65535, got {port!r}"
    return m["host"], port, locator.startswith("[")


def listen_address(host: str, *, bracketed: bool = False) -> tuple[Address, bool] | None:
    """The address a listen host binds, and whether it is written the standard way.

    ``None`` for a host name (not a numeric address). An empty host and ``*`` are the
    unspecified address. Numeric IPv4 forms are read as ``inet_aton`` reads them (the
    resolver's reading): ``0`` is ``0.0.0.0``, ``127.1`` is ``127.0.0.1``.
    """
    if host in ("", "*"):
        return ipaddress.IPv4Address(0), False
    if bracketed:
        try:
            return ipaddress.IPv6Address(host), True
        except ValueError:
            return None
    try:
        return ipaddress.IPv4Address(host), True
    except ValueError:
        pass
    if set(host) <= _INET_ATON_CHARS:
        try:
            return ipaddress.IPv4Address(socket.inet_aton(host)), False
        except OSError:
            return None
    return None


def _effective(addr: Address) -> Address:
    """An IPv4-mapped IPv6 address is its IPv4 address."""
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        return addr.ipv4_mapped
    return addr


def allow_problem(address: object) -> str | None:
    """Why an ``allow_listen`` entry is unacceptable, or None.

    An entry is one interface address written the standard way (``10.0.0.5``,
    ``fd00::5``), not the unspecified address, not a name.
    """
    if not isinstance(address, str):
        return f"expected an interface address such as 10.0.0.5, got {address!r}"
    try:
        addr = ipaddress.ip_address(address)
    except ValueError:
        return f"expected an interface address such as 10.0.0.5 or fd00::5, got {address!r}"
    if _effective(addr).is_unspecified:
        return f"{address!r} is every interface; name the cell network's own address"
    if _effective(addr).is_multicast:
        return f"{address!r} is a multicast address; name the cell network's own address"
    return None


def _case_problem(endpoint: str, proto: str) -> str | None:
    if endpoint.startswith(proto):
        return None
    return (f"{endpoint!r}: write the protocol in lower case ({proto}/...); Zenoh does "
            f"not know {endpoint.partition('/')[0]!r}")


def endpoint_problem(endpoint: str, *, listen: bool, allow: Iterable[str] = ()) -> str | None:
    """Why a Zenoh endpoint is unacceptable, or None.

    Parameters
    ----------
    endpoint : str
        ``PROTO/HOST:PORT``, e.g. ``tcp/127.0.0.1:7447``.
    listen : bool
        A listen endpoint (binds a socket: loopback or ``allow`` only) rather than a
        connect endpoint (only the form is checked).
    allow : iterable of str
        Interface addresses a listen endpoint may also name (``[zenoh] allow_listen``).
        The unspecified address is refused even when listed.
    """
    parts = _split(endpoint)
    if parts is None:
        return f"expected an endpoint like {_EXAMPLE}, got {endpoint!r}"
    if not listen:
        return None
    proto, locator = parts
    if proto in LOCAL_PROTOCOLS:
        return _case_problem(endpoint, proto)
    if proto not in IP_PROTOCOLS:
        return (f"{endpoint!r}: celld listens on {', '.join(sorted(IP_PROTOCOLS))} or "
                f"{', '.join(sorted(LOCAL_PROTOCOLS))} endpoints only, got {proto!r}")
    split = _host_port(locator)
    if isinstance(split, str):
        return f"{endpoint!r}: {split} (e.g. {_EXAMPLE})"
    host, _, bracketed = split
    if any(c.isspace() for c in host):
        return f"{endpoint!r}: the host contains white space"
    read = listen_address(host, bracketed=bracketed)
    if read is None:
        if host.lower() == "localhost" and not bracketed:
            return _case_problem(endpoint, proto)
        return (f"{endpoint!r}: listen on an address, not the host name {host!r} (a name "
                "is resolved at start-up, possibly to every interface or to an address "
                "that changes); use 127.0.0.1, [::1] or localhost, or an interface address "
                "listed in [zenoh] allow_listen")
    addr, standard = read
    bound = _effective(addr)
    if bound.is_unspecified:
        spelled = "" if host in ("0.0.0.0", "::") else f" ({host!r} is {addr})"
        return (f"{endpoint!r} listens on every interface{spelled}; name one address "
                f"(e.g. {_EXAMPLE}, or the cell network's own address listed in "
                "[zenoh] allow_listen)")
    if not standard:
        return (f"{endpoint!r}: {host!r} is a non-standard spelling of {addr}; write "
                f"{addr} so that the log shows what is bound")
    if bound.is_loopback:
        return _case_problem(endpoint, proto)
    allowed = set()
    for a in allow:
        try:
            allowed.add(_effective(ipaddress.ip_address(a)))
        except ValueError:
            continue  # allow_problem() refuses it where the list is read
    if bound in allowed:
        return _case_problem(endpoint, proto)
    return (f"{endpoint!r} listens on {addr}, which is not a loopback address; to serve a "
            f"multi-machine cell, list it in [zenoh] allow_listen (e.g. allow_listen = "
            f"[\"{addr}\"])")


def viewer_url_problem(url: object) -> str | None:
    """Why a Rerun viewer URL is not a loopback ``rerun+http://HOST:PORT/...``, or None."""
    example = "rerun+http://127.0.0.1:9876/proxy"
    if not isinstance(url, str):
        return f"expected a loopback viewer address such as {example}, got {url!r}"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        return f"expected a loopback viewer address such as {example}, got {url!r}"
    host = parts.hostname
    if (parts.scheme.lower() != "rerun+http" or host is None or port is None
            or parts.username is not None or parts.password is not None
            or any(c.isspace() for c in url)):
        return f"expected a loopback viewer address such as {example}, got {url!r}"
    if host == "localhost":
        return None
    read = listen_address(host, bracketed=":" in host)
    if read is None or not read[1] or not _effective(read[0]).is_loopback:
        return (f"expected a loopback viewer address such as {example}, got {url!r} "
                f"(host {host!r})")
    return None
