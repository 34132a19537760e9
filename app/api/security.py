"""Security headers on every response (ASGI middleware).

Every response gets ``X-Content-Type-Options: nosniff`` and a referrer policy.
HTML pages get a Content-Security-Policy unless the route set its own: the
viewer's pages (its index.html also as a static file) the viewer's policy,
others (the API docs) at least ``frame-ancestors 'none'``.
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class SecurityHeaders:
    """Adds the headers to every HTTP response of ``app``.

    Parameters
    ----------
    app : ASGI app
    viewer_csp : str
        The policy of HTML under ``/viewer/``.
    """

    def __init__(self, app: ASGIApp, viewer_csp: str):
        self.app, self.viewer_csp = app, viewer_csp

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        viewer = scope.get("path", "").startswith("/viewer/")

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                h = MutableHeaders(scope=message)
                h.setdefault("X-Content-Type-Options", "nosniff")
                h.setdefault("Referrer-Policy", "no-referrer")
                if h.get("content-type", "").startswith("text/html") and "content-security-policy" not in h:
                    h["Content-Security-Policy"] = self.viewer_csp if viewer else "frame-ancestors 'none'"
            await send(message)

        await self.app(scope, receive, send_with_headers)
