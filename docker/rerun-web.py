#!/usr/bin/env python3
"""Entrypoint of the seasim Rerun viewer image (docker/rerun.Dockerfile). Python stdlib only.

`rerun-web serve [RERUN_ARGS...]` runs the wheel's native viewer binary as

    rerun --serve-web --bind 0.0.0.0 --port $RERUN_GRPC_PORT \
          --web-viewer-port $RERUN_VIEWER_INTERNAL_PORT --server-memory-limit $RERUN_SERVER_MEMORY_LIMIT

i.e. the gRPC proxy that SDKs (the seasim workers) log to on 0.0.0.0:9876, plus Rerun's own web
viewer server. Rerun's viewer page only connects to a server named in its `?url=` query; opened
bare it shows the welcome screen. So this script puts a small front on 0.0.0.0:$RERUN_WEB_PORT
(9090): `/` without `url` redirects to `/?url=rerun+http://<host the browser used>:<gRPC port>/proxy`
and every other request is passed through to Rerun's viewer server. The web viewer therefore
connects to the gRPC proxy by default, from whatever host name it is opened under.

`rerun-web healthcheck` exits 0 when both the gRPC port accepts connections and the front serves
the viewer page, else 1 (the image's HEALTHCHECK).

Environment:
  RERUN_GRPC_PORT             gRPC port inside the container (default 9876)
  RERUN_WEB_PORT              web viewer port inside the container (default 9090)
  RERUN_VIEWER_INTERNAL_PORT  port of Rerun's own viewer server behind the front (default 9091)
  RERUN_SERVER_MEMORY_LIMIT   data the gRPC proxy buffers for late viewers (default 1GiB)
  RERUN_PUBLIC_GRPC_URL       the URL the browser connects to, when the default (the page's host
                              name and RERUN_PUBLIC_GRPC_PORT) is wrong, e.g. behind a proxy
  RERUN_PUBLIC_GRPC_PORT      the host port the gRPC port is published on (default RERUN_GRPC_PORT)
  RERUN_BIN                   the native rerun binary (default: the rerun-sdk wheel's)
"""

from __future__ import annotations

import http.client
import http.server
import os
import signal
import socket
import subprocess
import sys
import threading
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

HOP_BY_HOP = {
    "connection",
    "keep-alive",
    "proxy-authenticate",
    "proxy-authorization",
    "te",
    "trailer",
    "transfer-encoding",
    "upgrade",
}


def env_port(name: str, default: int) -> int:
    return int(os.environ.get(name) or default)


def rerun_binary() -> str:
    """The native binary, not the `rerun` console script: that one is a Python launcher running
    the binary as a child, which would not get our SIGTERM."""
    explicit = os.environ.get("RERUN_BIN")
    if explicit:
        return explicit
    import rerun_cli  # the rerun-sdk wheel's package; its .pth file puts it on sys.path

    return str(Path(rerun_cli.__file__).resolve().parent / "rerun")


class Front(http.server.BaseHTTPRequestHandler):
    """Redirects the bare viewer page to one that names the gRPC proxy, passes the rest through."""

    server_version = "seasim-rerun-web"
    upstream_port = 9091
    grpc_port = 9876
    public_url: str | None = None

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (stdlib's name)
        pass  # the viewer's assets are many requests; keep the container log for errors

    def default_grpc_url(self) -> str:
        if self.public_url:
            return self.public_url
        host = self.headers.get("Host") or "localhost"
        name = urllib.parse.urlsplit(f"//{host}").hostname or "localhost"
        if ":" in name:  # an IPv6 literal
            name = f"[{name}]"
        return f"rerun+http://{name}:{self.grpc_port}/proxy"

    def do_GET(self) -> None:  # noqa: N802 (stdlib's name)
        self.forward(send_body=True)

    def do_HEAD(self) -> None:  # noqa: N802 (stdlib's name)
        self.forward(send_body=False)

    def forward(self, send_body: bool) -> None:
        parts = urllib.parse.urlsplit(self.path)
        query = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
        if parts.path in ("", "/", "/index.html") and not any(k == "url" for k, _ in query):
            grpc = urllib.parse.quote(self.default_grpc_url(), safe=":/[]")
            rest = urllib.parse.urlencode(query)
            self.send_response(302)
            self.send_header("Location", f"/?url={grpc}" + (f"&{rest}" if rest else ""))
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        conn = http.client.HTTPConnection("127.0.0.1", self.upstream_port, timeout=30)
        try:
            headers = {k: v for k, v in self.headers.items() if k.lower() not in HOP_BY_HOP}
            conn.request(self.command, self.path, headers=headers)
            resp = conn.getresponse()
            self.send_response(resp.status, resp.reason)
            for k, v in resp.getheaders():
                if k.lower() not in HOP_BY_HOP and k.lower() not in ("server", "date"):
                    self.send_header(k, v)
            self.end_headers()
            if send_body:
                while chunk := resp.read(64 * 1024):
                    self.wfile.write(chunk)
        except OSError as e:
            try:
                self.send_error(502, f"rerun web viewer unavailable: {e}")
            except OSError:
                pass
        finally:
            conn.close()


def serve(extra: list[str]) -> int:
    grpc_port = env_port("RERUN_GRPC_PORT", 9876)
    web_port = env_port("RERUN_WEB_PORT", 9090)
    inner_port = env_port("RERUN_VIEWER_INTERNAL_PORT", 9091)
    argv = [
        rerun_binary(),
        "--serve-web",
        "--bind",
        "0.0.0.0",
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(inner_port),
        "--server-memory-limit",
        os.environ.get("RERUN_SERVER_MEMORY_LIMIT") or "1GiB",
        *extra,
    ]
    print("rerun-web: " + " ".join(argv), flush=True)
    child = subprocess.Popen(argv)

    Front.upstream_port = inner_port
    Front.grpc_port = env_port("RERUN_PUBLIC_GRPC_PORT", grpc_port)
    Front.public_url = os.environ.get("RERUN_PUBLIC_GRPC_URL") or None
    httpd = http.server.ThreadingHTTPServer(("0.0.0.0", web_port), Front)
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    print(
        f"rerun-web: web viewer on http://0.0.0.0:{web_port} (connects to the gRPC proxy on port "
        f"{Front.grpc_port} by default), gRPC on 0.0.0.0:{grpc_port}",
        flush=True,
    )

    def stop(signum: int, _frame: object) -> None:
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        code = child.wait()
    finally:
        httpd.shutdown()
        httpd.server_close()
    return code if code >= 0 else 128 - code


def healthcheck() -> int:
    grpc_port = env_port("RERUN_GRPC_PORT", 9876)
    web_port = env_port("RERUN_WEB_PORT", 9090)
    try:
        with socket.create_connection(("127.0.0.1", grpc_port), timeout=3):
            pass
        # With `url` given the front does not redirect: this is Rerun's own page, passed through.
        page = f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp://127.0.0.1:{grpc_port}/proxy"
        with urllib.request.urlopen(page, timeout=3) as resp:
            return 0 if resp.status == 200 else 1
    except (OSError, urllib.error.URLError) as e:
        print(f"rerun-web healthcheck: {e}", file=sys.stderr)
        return 1


def main(argv: list[str]) -> int:
    command = argv[1] if len(argv) > 1 else "serve"
    if command == "serve":
        return serve(argv[2:])
    if command == "healthcheck":
        return healthcheck()
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
