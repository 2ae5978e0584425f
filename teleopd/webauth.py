"""Bearer-token authentication and optional TLS for teleopd's web endpoints (dashboard, Foxglove bridge).

A server calls `add_web_auth_args(parser)` and, at start, `WebAuth.from_args(args, host)`: that refuses a
non-loopback bind without a token (unless --insecure-public), reads the token file and builds the TLS
context. aiohttp servers add `auth.middleware()`; other servers call `is_authorized(headers, query, token)`
on each request (and on the WebSocket upgrade) and answer 401 when it is False.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import ipaddress
import logging
import os
import ssl
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from aiohttp import web
from aiohttp.abc import AbstractAccessLogger

__all__ = ["WebAuth", "WebAuthError", "RedactingAccessLogger", "add_web_auth_args", "check_exposure", "is_authorized",
           "is_loopback", "load_token", "middleware", "ssl_context"]

log = logging.getLogger("teleopd.webauth")

MIN_TOKEN_CHARS = 16
TOKEN_HINT = "make one with: python3 -c 'import secrets; print(secrets.token_urlsafe(32))' > FILE; chmod 600 FILE"


class WebAuthError(ValueError):
    """A web endpoint cannot start as configured (exposure without a token, a bad token file, half a TLS pair)."""


def add_web_auth_args(parser: argparse.ArgumentParser) -> None:
    """Add --token-file, --insecure-public, --tls-cert and --tls-key to a web server's parser."""
    g = parser.add_argument_group("web access")
    g.add_argument("--token-file", metavar="FILE",
                   help="require this token (Authorization: Bearer TOKEN, or ?token=TOKEN) on every request")
    g.add_argument("--insecure-public", action="store_true",
                   help="allow a non-loopback address without --token-file (anyone who reaches the port sees the data)")
    g.add_argument("--tls-cert", metavar="PEM", help="serve HTTPS/WSS with this certificate chain (needs --tls-key)")
    g.add_argument("--tls-key", metavar="PEM", help="private key of --tls-cert")


def is_loopback(host: str) -> bool:
    """True when `host` binds loopback only ("localhost", 127.0.0.0/8, ::1); wildcards and names are not."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name may resolve to anything: treat it as exposed


def check_exposure(host: str, args: argparse.Namespace) -> None:
    """Raise WebAuthError when `host` is not loopback and neither --token-file nor --insecure-public was given."""
    if is_loopback(host) or getattr(args, "token_file", None) or getattr(args, "insecure_public", False):
        return
    raise WebAuthError(
        f"refusing to serve on {host or 'all interfaces'} without a token: anyone who can reach the port would see "
        f"the live data (depth images of people). Pass --token-file FILE ({TOKEN_HINT}), bind 127.0.0.1, "
        "or pass --insecure-public to serve it openly anyway.")


def load_token(path: str | os.PathLike) -> str:
    """The token in `path` (surrounding whitespace stripped); WebAuthError if missing, empty or too short."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8").strip()
    except OSError as e:
        raise WebAuthError(f"--token-file {p}: cannot read it ({e.strerror or e})") from e
    if len(text) < MIN_TOKEN_CHARS or any(c.isspace() for c in text):
        raise WebAuthError(f"--token-file {p}: the token must be one word of at least {MIN_TOKEN_CHARS} characters "
                           f"({TOKEN_HINT})")
    if p.stat().st_mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("token file %s is readable by other users; chmod 600 it", p)
    return text


def _presented(headers: Mapping[str, str], query: Mapping[str, str]) -> str | None:
    auth = headers.get("Authorization") or headers.get("authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    return query.get("token") or None


def is_authorized(headers: Mapping[str, str], query: Mapping[str, str], token: str | None) -> bool:
    """True when no token is required, or the request carries it (Bearer header or ?token=; constant-time compare)."""
    if token is None:
        return True
    presented = _presented(headers, query)
    if presented is None:
        return False
    # Digests of equal length: the comparison time says nothing about the token, not even its length.
    return hmac.compare_digest(hashlib.sha256(presented.encode()).digest(), hashlib.sha256(token.encode()).digest())


def _unauthorized() -> web.Response:
    return web.Response(status=401, text="401: this endpoint needs its token (Authorization: Bearer TOKEN, or "
                        "open the page with ?token=TOKEN; the token is in the server's --token-file)\n",
                        headers={"WWW-Authenticate": 'Bearer realm="teleopd"'})


def _host_name(host_header: str) -> str:
    """The name part of a Host header ("127.0.0.1:8080" -> "127.0.0.1", "[::1]:80" -> "::1")."""
    if host_header.startswith("["):
        return host_header[1:].split("]", 1)[0]
    return host_header.rsplit(":", 1)[0] if host_header.count(":") == 1 else host_header


def middleware(token: str | None, same_origin_websockets: bool = True, loopback_names_only: bool = False):
    """aiohttp middleware: 401 without the token (WebSocket upgrades included); cross-origin WebSockets refused.

    loopback_names_only: refuse requests whose Host is not a loopback name (DNS rebinding of a tokenless
    loopback server: a page of another site that resolves its own name to 127.0.0.1).
    """

    @web.middleware
    async def webauth(request: web.Request, handler):
        if loopback_names_only and not is_loopback(_host_name(request.host)):
            return web.Response(status=403, text="403: this server answers to loopback names only\n")
        if not is_authorized(request.headers, request.query, token):
            log.info("refused %s %s from %s: no valid token", request.method, request.path, request.remote)
            return _unauthorized()
        if same_origin_websockets and request.headers.get("Upgrade", "").lower() == "websocket":
            # A page on another site must not read the stream through the user's browser (with or without token).
            origin = request.headers.get("Origin")
            if origin is not None and origin.split("://", 1)[-1] != request.host:
                return web.Response(status=403, text="403: cross-origin WebSocket refused\n")
        return await handler(request)

    return webauth


def ssl_context(cert: str | None, key: str | None) -> ssl.SSLContext | None:
    """A server TLS context for --tls-cert/--tls-key (None without them); WebAuthError for half a pair, bad files."""
    if not cert and not key:
        return None
    if not (cert and key):
        raise WebAuthError("--tls-cert and --tls-key go together: give both or neither")
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(cert, key)
    except (OSError, ssl.SSLError) as e:
        raise WebAuthError(f"--tls-cert {cert} / --tls-key {key}: cannot load them ({e})") from e
    return ctx


class RedactingAccessLogger(AbstractAccessLogger):
    """aiohttp access log without the query string (it may carry ?token=)."""

    def log(self, request, response, time):
        self.logger.info("%s %s %s %d %.1fms", request.remote, request.method, request.path, response.status,
                         time * 1000)


@dataclass(frozen=True)
class WebAuth:
    """What a web server enforces: the token (None = open) and the TLS context (None = plain HTTP)."""

    token: str | None = None
    ssl: ssl.SSLContext | None = None
    loopback: bool = False  # tokenless on loopback: requests must name a loopback host (behind a proxy: use a token)

    @classmethod
    def from_args(cls, args: argparse.Namespace, host: str) -> "WebAuth":
        """Check exposure, load the token and TLS from the parsed add_web_auth_args options (WebAuthError if wrong)."""
        check_exposure(host, args)
        token = load_token(args.token_file) if getattr(args, "token_file", None) else None
        if token is None and not is_loopback(host):
            log.warning("serving on %s WITHOUT a token (--insecure-public): anyone who reaches the port sees the data",
                        host or "all interfaces")
        return cls(token, ssl_context(getattr(args, "tls_cert", None), getattr(args, "tls_key", None)),
                   loopback=token is None and is_loopback(host))

    @property
    def scheme(self) -> str:
        return "https" if self.ssl else "http"

    def allows(self, headers: Mapping[str, str], query: Mapping[str, str]) -> bool:
        """is_authorized with this server's token."""
        return is_authorized(headers, query, self.token)

    def middleware(self, same_origin_websockets: bool = True):
        """The aiohttp middleware for this token (and, on loopback, for loopback names only)."""
        return middleware(self.token, same_origin_websockets, loopback_names_only=self.loopback)
