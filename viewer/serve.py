"""Serve a viewer folder over HTTP on the loopback interface (browsers do not let a page fetch its files from
file://). Python's own threading HTTP server; nothing but the folder is served."""

from __future__ import annotations

import functools
import http.server
import mimetypes
import sys
import threading
from pathlib import Path

HOST = "127.0.0.1"  # never other interfaces


class _Handler(http.server.SimpleHTTPRequestHandler):
    extensions_map = {
        **http.server.SimpleHTTPRequestHandler.extensions_map,
        ".js": "text/javascript",  # module scripts need a JavaScript type, whatever the system's mime table says
        ".json": "application/json",
        ".bin": "application/octet-stream",
    }

    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass  # one line per request would bury the URL; errors still reach the page

    def end_headers(self):
        self.send_header("Cache-Control", "no-store")  # a rebuilt folder is seen on reload
        super().end_headers()


def server(folder: str | Path, port: int = 0) -> http.server.ThreadingHTTPServer:
    """A server for ``folder`` bound to 127.0.0.1 (``port`` 0: a free one); call ``serve_forever``."""
    mimetypes.init()
    handler = functools.partial(_Handler, directory=str(Path(folder)))
    try:
        return http.server.ThreadingHTTPServer((HOST, port), handler)
    except OSError as e:
        raise OSError(e.errno, f"cannot listen on {HOST}:{port} ({e.strerror})") from None


def url(httpd: http.server.ThreadingHTTPServer) -> str:
    return f"http://{HOST}:{httpd.server_address[1]}/index.html"


def serve_in_thread(folder: str | Path, port: int = 0) -> http.server.ThreadingHTTPServer:
    """Start serving in a daemon thread (tests, notebooks); stop with ``shutdown()`` and ``server_close()``."""
    httpd = server(folder, port)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def serve(folder: str | Path, port: int = 0) -> None:
    """Serve until Ctrl-C, printing the URL first."""
    httpd = server(folder, port)
    print(f"ndae view: serving {folder} at {url(httpd)} (Ctrl-C stops)", flush=True)
    try:
        httpd.serve_forever()
    except KeyboardInterrupt:
        print("\nndae view: stopped", file=sys.stderr)
    finally:
        httpd.server_close()
