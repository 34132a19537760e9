"""Webhook delivery that cannot be turned against the service's own network.

A callback URL is http(s) only; its host is resolved once, every address it
resolves to must be public (not loopback, private, link-local, multicast,
reserved or unspecified) unless the operator allows it
(``HEIGHTCUT_CALLBACK_ALLOW``: comma-separated addresses or CIDR networks),
and the connection goes to the checked address (no second lookup to rebind).
Redirects are not followed. What a tenant sees is only delivered or failed.
"""

from __future__ import annotations

import http.client
import ipaddress
import socket
import ssl
import urllib.parse
from dataclasses import dataclass

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address
Network = ipaddress.IPv4Network | ipaddress.IPv6Network


class CallbackRefused(ValueError):
    """The URL is not one the service may call (scheme or internal address)."""


class CallbackUnresolvable(CallbackRefused):
    """The URL's host does not resolve (now: it may later)."""


def allow_list(spec: str) -> list[Network]:
    """Networks from ``"10.0.0.5, 192.168.1.0/24"``.

    Raises
    ------
    ValueError
        An entry that is not an address or network.
    """
    out = []
    for part in (p.strip() for p in spec.split(",")):
        if part:
            out.append(ipaddress.ip_network(part, strict=False))
    return out


def _internal(ip: IPAddress) -> bool:
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback or ip.is_private or ip.is_link_local or ip.is_multicast or ip.is_reserved or \
        ip.is_unspecified


@dataclass(frozen=True)
class Target:
    """A checked callback destination."""

    scheme: str
    host: str
    port: int
    path: str
    ip: str


def check_url(url: str, allow: list[Network]) -> Target:
    """Resolve ``url`` and check it may be called.

    Raises
    ------
    CallbackRefused
        Not http(s), no host, unresolvable, or resolving to an internal
        address that ``allow`` does not list.
    """
    u = urllib.parse.urlsplit(url)
    if u.scheme not in ("http", "https") or not u.hostname:
        raise CallbackRefused("callback_url must be an http(s) URL with a host")
    port = u.port or (443 if u.scheme == "https" else 80)
    try:
        infos = socket.getaddrinfo(u.hostname, port, type=socket.SOCK_STREAM)
    except socket.gaierror:
        raise CallbackUnresolvable(f"callback host {u.hostname!r} does not resolve") from None
    ips = [ipaddress.ip_address(i[4][0].split("%")[0]) for i in infos]
    for ip in ips:
        if _internal(ip) and not any(ip in n for n in allow):
            raise CallbackRefused(f"callback host {u.hostname!r} resolves to an internal address")
    path = (u.path or "/") + (f"?{u.query}" if u.query else "")
    return Target(u.scheme, u.hostname, port, path, str(ips[0]))


class _PinnedHTTPS(http.client.HTTPSConnection):
    """HTTPS to a fixed address, certificate checked for the URL's host name."""

    def __init__(self, ip: str, host: str, port: int, timeout: float):
        super().__init__(host, port, timeout=timeout, context=ssl.create_default_context())
        self._ip = ip

    def connect(self) -> None:
        sock = socket.create_connection((self._ip, self.port), self.timeout)
        self.sock = self._context.wrap_socket(sock, server_hostname=self.host)  # type: ignore[attr-defined]


def post(target: Target, body: bytes, headers: dict[str, str], timeout: float = 10.0) -> int:
    """POST ``body`` to the checked target; the response status (redirects are not followed).

    Raises
    ------
    OSError
        Connection failures and timeouts.
    """
    conn: http.client.HTTPConnection
    if target.scheme == "https":
        conn = _PinnedHTTPS(target.ip, target.host, target.port, timeout)
    else:
        conn = http.client.HTTPConnection(target.ip, target.port, timeout=timeout)
    try:
        conn.request("POST", target.path, body=body, headers={**headers, "Host": target.host})
        return conn.getresponse().status
    finally:
        conn.close()
