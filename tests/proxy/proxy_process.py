"""`fleet proxy` as a child process (`python -m udp_proxy.cli`), for tests of the real shell."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from proxy_helpers import TIMEOUT_S

from udp_proxy.link_state import Address

READY = re.compile(
    r"proxy (?:on|standing by for) udp://([\d.]+):(\d+), metrics http://([\d.]+):(\d+)"
)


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
        self._reader = threading.Thread(target=self._read_log, daemon=True)
        self._reader.start()

    def _read_log(self) -> None:
        """Keep reading stderr after ready, so a chatty child never blocks on a full pipe."""
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.log.append(line)

    def read_log(self) -> list[str]:
        """Return the lines logged so far."""
        return list(self.log)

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
        self._reader.join(timeout=TIMEOUT_S)
        return code

    def kill(self) -> None:
        """SIGKILL: no final save, no cleanup, as a crash."""
        self.process.kill()
        self.process.wait(timeout=TIMEOUT_S)
