"""A tiny HTTP server for `/healthz`, `/readyz` and Prometheus `/metrics`.

Kubernetes probes and the operator read these; the server runs on its own thread and only
calls the callables it is given, so the node's control loop never waits on a scrape.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

PROMETHEUS_TEXT = "text/plain; version=0.0.4; charset=utf-8"


class ProbeServer:
    """Serve health, readiness and metrics at ``host:port`` (port 0 picks a free one)."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        healthy: Callable[[], bool],
        ready: Callable[[], bool],
        metrics: Callable[[], str],
    ) -> None:
        routes: dict[str, Callable[[], tuple[int, str, str]]] = {
            "/healthz": lambda: _probe(healthy()),
            "/readyz": lambda: _probe(ready()),
            "/metrics": lambda: (200, PROMETHEUS_TEXT, metrics()),
        }
        self._server = ThreadingHTTPServer((host, port), _handler(routes))
        self._server.daemon_threads = True
        self._thread = threading.Thread(
            target=self._server.serve_forever, daemon=True, name="probe-server"
        )

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port); the kernel picks the port when asked for 0."""
        host, port = self._server.server_address[:2]
        return str(host), int(port)

    @property
    def port(self) -> int:
        """The bound port."""
        return self.address[1]

    def start(self) -> ProbeServer:
        """Start serving in the background."""
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and release the socket (also when never started)."""
        if self._thread.is_alive():
            self._server.shutdown()
        self._server.server_close()


def _probe(ok: bool) -> tuple[int, str, str]:
    return (200, "text/plain", "ok\n") if ok else (503, "text/plain", "not ready\n")


def _handler(routes: dict[str, Callable[[], tuple[int, str, str]]]) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            route = routes.get(self.path.split("?", 1)[0])
            code, content_type, body = route() if route else (404, "text/plain", "not found\n")
            data = body.encode()
            self.send_response(code)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, format: str, *args: Any) -> None:
            """Stay quiet: probes arrive every second."""

    return Handler


def histogram_lines(
    name: str,
    help_text: str,
    labels: str,
    buckets: Sequence[tuple[float, int]],
    total: float,
    count: int,
) -> list[str]:
    """Render one Prometheus histogram: cumulative ``_bucket`` lines, ``_sum`` and ``_count``.

    ``buckets`` pairs each upper bound with the number of observations at or below it; the
    ``+Inf`` bucket is ``count``. ``labels`` is label text (``a="b"``) or empty.
    """
    prefix = f"{labels}," if labels else ""
    suffix = f"{{{labels}}}" if labels else ""
    lines = [f"# HELP {name} {help_text}", f"# TYPE {name} histogram"]
    lines += [f'{name}_bucket{{{prefix}le="{bound:g}"}} {below}' for bound, below in buckets]
    lines += [
        f'{name}_bucket{{{prefix}le="+Inf"}} {count}',
        f"{name}_sum{suffix} {total}",
        f"{name}_count{suffix} {count}",
    ]
    return lines


def metric_lines(
    name: str, help_text: str, kind: str, samples: dict[str, float] | float
) -> list[str]:
    """Render one Prometheus metric; ``samples`` maps label text (``a="b"``) to values."""
    lines = [f"# HELP {name} {help_text}", f"# TYPE {name} {kind}"]
    if isinstance(samples, dict):
        lines += [f"{name}{{{labels}}} {value}" for labels, value in samples.items()]
    else:
        lines.append(f"{name} {samples}")
    return lines
