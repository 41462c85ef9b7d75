"""`fleet proxy` as a child process (`python -m udp_proxy.cli`), for tests of the real shell."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from proxy_helpers import TIMEOUT_S

from udp_proxy.link_state import Address

READY = re.compile(r"proxy on udp://([\d.]+):(\d+), metrics http://([\d.]+):(\d+)")


class ProxyProcess:
    """A `python -m udp_proxy.cli` child process and the addresses it logged."""

    def __init__(self, key_file: Path, *extra: str, fleet: str = "t") -> None:
        command = [sys.executable, "-m", "udp_proxy.cli", "--key", str(key_file), "--fleet", fleet]
        command += ["--listen", "127.0.0.1:0", "--metrics", "127.0.0.1:0", *extra]
        self.process = subprocess.Popen(
            command, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
        )
        self.log: list[str] = []
        self.udp, self.http = self._wait_ready()

    def _wait_ready(self) -> tuple[Address, Address]:
        assert self.process.stderr is not None
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            if not line:
                break
            self.log.append(line)
            match = READY.search(line)
            if match:
                host, port, http_host, http_port = match.groups()
                return (host, int(port)), (http_host, int(http_port))
        raise AssertionError("the proxy never logged its addresses:\n" + "".join(self.log))

    def stop(self) -> int:
        self.process.send_signal(signal.SIGTERM)
        code = self.process.wait(timeout=TIMEOUT_S)
        assert self.process.stderr is not None
        self.log.extend(self.process.stderr.readlines())
        return code

    def kill(self) -> None:
        """SIGKILL: no final save, no cleanup, as a crash."""
        self.process.kill()
        self.process.wait(timeout=TIMEOUT_S)
