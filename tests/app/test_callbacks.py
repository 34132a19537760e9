"""Callbacks cannot reach the service's own network (app.callbacks)."""

import http.server
import threading

import pytest

from app.callbacks import CallbackRefused, CallbackUnresolvable, allow_list, check_url, post


@pytest.mark.parametrize("url", [
    "http://127.0.0.1:8000/hook", "http://localhost/hook", "http://[::1]/hook", "http://0x7f000001/hook",
    "http://2130706433/hook", "http://10.1.2.3/hook", "http://192.168.0.7/", "http://169.254.169.254/latest",
    "http://[::ffff:127.0.0.1]/", "http://0.0.0.0/", "http://224.0.0.1/", "ftp://example.com/x", "file:///etc/passwd",
])
def test_internal_and_non_http_targets_are_refused(url):
    with pytest.raises(CallbackRefused):
        check_url(url, [])


def test_public_address_passes_and_the_allow_list_opens_internal_ones():
    t = check_url("https://93.184.216.34:8443/hooks?a=1", [])
    assert (t.scheme, t.ip, t.port, t.path) == ("https", "93.184.216.34", 8443, "/hooks?a=1")
    assert check_url("http://127.0.0.1:9/x", allow_list("127.0.0.1, 10.0.0.0/8")).ip == "127.0.0.1"
    with pytest.raises(CallbackRefused):
        check_url("http://127.0.0.2:9/x", allow_list("127.0.0.1"))
    with pytest.raises(ValueError):
        allow_list("not-an-address")


def test_unresolvable_host_is_its_own_case():
    with pytest.raises(CallbackUnresolvable):
        check_url("http://no-such-host.invalid/hook", [])


class _Recorder(http.server.BaseHTTPRequestHandler):
    hits: list = []
    status = 200
    location = ""

    def do_POST(self):  # noqa: N802 (http.server's name)
        self.rfile.read(int(self.headers.get("Content-Length", 0)))
        type(self).hits.append((self.path, self.headers.get("Host")))
        self.send_response(type(self).status)
        if type(self).location:
            self.send_header("Location", type(self).location)
        self.end_headers()

    def log_message(self, *a):
        pass


def _serve(handler):
    srv = http.server.HTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def test_post_goes_to_the_checked_address_and_follows_no_redirect():
    class Inner(_Recorder):
        hits = []

    class Outer(_Recorder):
        hits = []
        status = 302

    inner = _serve(Inner)
    Outer.location = f"http://127.0.0.1:{inner.server_port}/internal"
    outer = _serve(Outer)
    try:
        allow = allow_list("127.0.0.1")
        assert post(check_url(f"http://127.0.0.1:{outer.server_port}/hook?x=1", allow), b"{}", {}) == 302
        assert Outer.hits == [("/hook?x=1", "127.0.0.1")] and Inner.hits == []  # the redirect was not followed
    finally:
        inner.shutdown()
        outer.shutdown()
