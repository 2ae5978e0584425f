"""The public face of `teleopd foxglove`: token, TLS and origin checks in front of the foxglove-sdk server.

foxglove-sdk's server has no authentication hook, so it listens on loopback only and this aiohttp server
relays each authorized WebSocket (subprotocol foxglove.sdk.v1) to it, frame for frame, both ways.
"""

from __future__ import annotations

import asyncio
import logging

import aiohttp
from aiohttp import web

from ..webauth import RedactingAccessLogger, WebAuth, is_loopback

__all__ = ["FOXGLOVE_ORIGINS", "SUBPROTOCOL", "gateway_app"]

log = logging.getLogger("teleopd.foxglove")

SUBPROTOCOL = "foxglove.sdk.v1"
# Without a token, only these pages may open the stream through a user's browser (the desktop app and
# native clients send no Origin); with a token, the token is the gate and any origin may present it.
FOXGLOVE_ORIGINS = ("https://app.foxglove.dev", "https://studio.foxglove.dev")


def _origin_allowed(origin: str | None, auth: WebAuth) -> bool:
    if origin is None or auth.token is not None or origin in FOXGLOVE_ORIGINS:
        return True
    host = origin.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return is_loopback(host)


def gateway_app(auth: WebAuth, upstream: str) -> web.Application:
    """The aiohttp app relaying authorized WebSockets to the SDK server at `upstream` (ws://127.0.0.1:PORT)."""

    async def relay(request: web.Request) -> web.StreamResponse:
        if not _origin_allowed(request.headers.get("Origin"), auth):
            return web.Response(status=403, text="403: this origin may not open the stream without a token\n")
        client = web.WebSocketResponse(protocols=(SUBPROTOCOL,), max_msg_size=0)
        if not client.can_prepare(request).ok:
            return web.Response(status=426, text=f"426: a WebSocket with subprotocol {SUBPROTOCOL} is expected\n")
        await client.prepare(request)
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(upstream, protocols=(SUBPROTOCOL,), max_msg_size=0) as server:
                async def pump(src, dst) -> None:
                    async for msg in src:
                        if msg.type == aiohttp.WSMsgType.TEXT:
                            await dst.send_str(msg.data)
                        elif msg.type == aiohttp.WSMsgType.BINARY:
                            await dst.send_bytes(msg.data)
                        else:
                            break

                tasks = [asyncio.create_task(pump(client, server)), asyncio.create_task(pump(server, client))]
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for task in tasks:
                    task.cancel()
        await client.close()
        return client

    # Origins are checked above (Foxglove's pages are cross-origin by design); token and Host by webauth.
    app = web.Application(middlewares=[auth.middleware(same_origin_websockets=False)])
    app.router.add_get("/", relay)
    return app


async def serve_gateway(auth: WebAuth, upstream: str, host: str, port: int, stop: asyncio.Event) -> None:
    """Serve until `stop` is set; prints the address clients use."""
    runner = web.AppRunner(gateway_app(auth, upstream), access_log_class=RedactingAccessLogger)
    await runner.setup()
    site = web.TCPSite(runner, host, port, ssl_context=auth.ssl)
    await site.start()
    bound = runner.addresses[0]
    scheme = "wss" if auth.ssl else "ws"
    shown = host if ":" not in host else f"[{host}]"
    print(f"foxglove: {scheme}://{shown}:{bound[1]} (subprotocol {SUBPROTOCOL})"
          f"{'?token=<the token file>' if auth.token else ''}; layout: deploy/foxglove-layout.json", flush=True)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
