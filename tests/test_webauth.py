"""Token authentication and TLS of the web endpoints: the pure checks, then the real `teleopd dashboard`."""

from __future__ import annotations

import argparse
import asyncio
import datetime
import ipaddress
import os
import ssl
import subprocess
import sys
import time

import aiohttp
import pytest
from multidict import CIMultiDict

from teleopd import webauth

from .conftest import ROOT, free_port
from .test_dashboard import CHROMIUM, CHROMIUM_ARGS, DashboardProcess

TOKEN = "s3cret-token-0123456789abcdef"


def args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    webauth.add_web_auth_args(p)
    return p.parse_args(argv)


def test_bearer_header_is_accepted():
    """`Authorization: Bearer TOKEN` authorizes, whatever the header's case."""
    assert webauth.is_authorized(CIMultiDict({"authorization": f"Bearer {TOKEN}"}), {}, TOKEN)
    assert webauth.is_authorized({"Authorization": f"bearer {TOKEN}"}, {}, TOKEN)


def test_query_token_is_accepted():
    """`?token=TOKEN` authorizes (what a browser can send on a page load and a WebSocket)."""
    assert webauth.is_authorized({}, {"token": TOKEN}, TOKEN)


def test_missing_or_wrong_token_is_refused():
    """No token, a wrong one, a prefix of it, or another scheme: refused."""
    for headers, query in (({}, {}), ({"Authorization": "Bearer nope"}, {}), ({}, {"token": TOKEN[:-1]}),
                           ({"Authorization": f"Basic {TOKEN}"}, {}), ({"Authorization": "Bearer "}, {})):
        assert not webauth.is_authorized(headers, query, TOKEN), (headers, query)


def test_no_token_configured_means_open():
    """Without a token (loopback, or --insecure-public) every request is authorized."""
    assert webauth.is_authorized({}, {}, None)


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.53", "::1", "[::1]", "localhost"])
def test_loopback_needs_no_token(host):
    """A loopback bind starts without a token."""
    webauth.check_exposure(host, args())


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "", "192.168.10.5", "dash.cell3.lan"])
def test_exposed_bind_without_token_is_refused(host):
    """Any other address (wildcards, LAN addresses, host names) needs --token-file or --insecure-public."""
    with pytest.raises(webauth.WebAuthError, match="--token-file"):
        webauth.check_exposure(host, args())
    webauth.check_exposure(host, args("--token-file", "t"))
    webauth.check_exposure(host, args("--insecure-public"))


def test_token_file_is_read_and_checked(tmp_path):
    """The token is the file's one word; empty, short, several words or a missing file are clear errors."""
    f = tmp_path / "token"
    f.write_text(f"  {TOKEN}\n")
    assert webauth.load_token(f) == TOKEN
    for bad in ("", "short", f"{TOKEN} {TOKEN}"):
        f.write_text(bad)
        with pytest.raises(webauth.WebAuthError, match="at least 16"):
            webauth.load_token(f)
    with pytest.raises(webauth.WebAuthError, match="cannot read"):
        webauth.load_token(tmp_path / "absent")


@pytest.mark.parametrize("header,name", [("127.0.0.1:8080", "127.0.0.1"), ("[::1]:8080", "::1"),
                                         ("localhost", "localhost"), ("::1", "::1"),
                                         ("evil.example:80", "evil.example")])
def test_host_header_name(header, name):
    """The name of a Host header, with or without port, IPv6 in brackets."""
    assert webauth._host_name(header) == name


def test_tls_needs_both_files():
    """--tls-cert without --tls-key (or the reverse) is refused; neither means plain HTTP."""
    assert webauth.ssl_context(None, None) is None
    with pytest.raises(webauth.WebAuthError, match="together"):
        webauth.ssl_context("cert.pem", None)


def self_signed(tmp_path) -> tuple[str, str]:
    """A certificate for 127.0.0.1 and its key (PEM files)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "dashboard")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=1))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False)
            .sign(key, hashes.SHA256()))
    cert_file, key_file = tmp_path / "web.pem", tmp_path / "web.key"
    cert_file.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_file.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return str(cert_file), str(key_file)


@pytest.fixture
def token_file(tmp_path):
    f = tmp_path / "dashboard.token"
    f.write_text(TOKEN + "\n")
    f.chmod(0o600)
    return f


async def _get(url: str, ssl_ctx=None, **kw) -> tuple[int, str]:
    async with aiohttp.ClientSession() as http:
        async with http.get(url, ssl=ssl_ctx or True, **kw) as r:
            return r.status, await r.text()


async def _ws_first(url: str, ssl_ctx=None, **kw):
    """The first message of a WebSocket, or the HTTP status its upgrade was refused with."""
    async with aiohttp.ClientSession() as http:
        try:
            async with http.ws_connect(url, ssl=ssl_ctx or True, **kw) as ws:
                return (await ws.receive_json(timeout=10))
        except aiohttp.WSServerHandshakeError as e:
            return e.status


def test_dashboard_refuses_requests_without_the_token(token_file):
    """`teleopd dashboard --token-file`: 401 for the page, API, assets and WebSocket without it; served with it."""
    dash = DashboardProcess("--token-file", str(token_file))
    try:
        dash.wait_ready()
        base = dash.url
        for path in ("", "api/stats", "api/config", "static/app.js"):
            assert asyncio.run(_get(base + path))[0] == 401, path
            assert asyncio.run(_get(base + path, params={"token": "wrong-token-0123456789"}))[0] == 401, path
        assert asyncio.run(_ws_first(base.replace("http", "ws") + "ws")) == 401
        assert asyncio.run(_ws_first(base.replace("http", "ws") + "ws?token=nope")) == 401

        status, page = asyncio.run(_get(base, params={"token": TOKEN}))
        assert status == 200 and f'/static/app.js?token={TOKEN}"' in page  # the assets carry the token on
        assert asyncio.run(_get(base + f"static/app.js?token={TOKEN}"))[0] == 200
        assert asyncio.run(_get(base + "api/stats", headers={"Authorization": f"Bearer {TOKEN}"}))[0] == 200
        hello = asyncio.run(_ws_first(base.replace("http", "ws") + f"ws?token={TOKEN}"))
        assert isinstance(hello, dict) and hello["kind"] == "hello", hello
        # A page of another site cannot open the stream through the user's browser, token or not.
        other_site = asyncio.run(_ws_first(base.replace("http", "ws") + f"ws?token={TOKEN}", origin="http://evil.example"))
        assert other_site == 403
    finally:
        dash.stop()


def test_tokenless_loopback_dashboard_answers_loopback_names_only():
    """Tokenless on 127.0.0.1: a request naming another host (DNS rebinding) gets 403; 127.0.0.1, localhost work."""
    dash = DashboardProcess()
    try:
        dash.wait_ready()
        port = dash.url.rsplit(":", 1)[1].strip("/")
        assert asyncio.run(_get(dash.url, headers={"Host": f"evil.example:{port}"}))[0] == 403
        rebound = {"Host": f"evil.example:{port}"}
        assert asyncio.run(_ws_first(dash.url.replace("http", "ws") + "ws", headers=rebound)) == 403
        assert asyncio.run(_get(dash.url))[0] == 200
        assert asyncio.run(_get(dash.url, headers={"Host": f"localhost:{port}"}))[0] == 200
    finally:
        dash.stop()


def test_dashboard_refuses_to_start_exposed_without_a_token():
    """--http 0.0.0.0:PORT without --token-file exits at once with an error naming the way out."""
    r = subprocess.run([sys.executable, "-m", "teleopd", "dashboard", "-l", f"tcp/127.0.0.1:{free_port()}",
                        "--http", f"0.0.0.0:{free_port()}"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "refusing to serve on 0.0.0.0 without a token" in r.stderr and "--insecure-public" in r.stderr


def test_dashboard_serves_https_with_tls_cert(tmp_path, token_file):
    """--tls-cert/--tls-key: the page is served over HTTPS (and still needs the token); plain HTTP gets nothing."""
    cert, key = self_signed(tmp_path)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "teleopd", "dashboard", "-l", f"tcp/127.0.0.1:{free_port()}",
                             "--http", f"127.0.0.1:{port}", "--token-file", str(token_file), "--tls-cert", cert,
                             "--tls-key", key], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"dashboard on https://127.0.0.1:{port}/"), line
        ctx = ssl.create_default_context(cafile=cert)
        url = f"https://127.0.0.1:{port}/"
        assert asyncio.run(_get(url, ctx))[0] == 401
        assert asyncio.run(_get(url, ctx, params={"token": TOKEN}))[0] == 200
        hello = asyncio.run(_ws_first(f"wss://127.0.0.1:{port}/ws?token={TOKEN}", ctx))
        assert isinstance(hello, dict) and hello["kind"] == "hello"
        with pytest.raises(aiohttp.ClientError):
            asyncio.run(_get(f"http://127.0.0.1:{port}/", params={"token": TOKEN}))
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (make system-deps)")
def test_page_opened_with_token_goes_live_in_chromium(token_file):
    """A browser opening /?token=TOKEN loads the assets and its WebSocket connects; without it, a 401 page."""
    from playwright.sync_api import sync_playwright

    dash = DashboardProcess("--token-file", str(token_file))
    try:
        dash.wait_ready()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            assert page.goto(dash.url).status == 401
            failed: list[str] = []
            page.on("requestfailed", lambda r: failed.append(r.url))
            page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
            assert page.goto(f"{dash.url}?token={TOKEN}").status == 200
            page.wait_for_function("() => document.getElementById('conn').textContent === 'live'", timeout=30_000)
            time.sleep(0.5)
            browser.close()
        assert not failed, failed
    finally:
        dash.stop()
