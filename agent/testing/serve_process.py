"""``python -m agent.serve`` as a child process, as an operator starts it: its output collected line by line, ready
when it prints the URL of its orders, stopped with SIGINT as Ctrl-C stops it (tests, benches)."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

from sitl_bridge.testing.process import stop_process

ROOT = Path(__file__).resolve().parents[2]
"""The repository's root (the service runs there)."""


class ServiceProcess:
    """``python -u -m agent.serve --http 127.0.0.1:0 ARGS`` in the repository's root, in a process group of its own
    (as a service manager starts it: ``os.killpg(proc.pid, ...)`` signals it and its embedded bridge together),
    stdout and stderr in ``lines``; ``url`` is the service's root (``http://127.0.0.1:PORT``, its orders under
    ``/orders``) once ``ready`` is set."""

    def __init__(self, *args: str):
        self.lines: list[str] = []
        self.url: str | None = None
        self.ready = threading.Event()
        self.proc = subprocess.Popen([sys.executable, "-u", "-m", "agent.serve", "--http", "127.0.0.1:0", *args],
                                     cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith("orders: http://"):
                self.url = line.split()[1].rsplit("/orders", 1)[0]
                self.ready.set()

    def output(self, last: int = 80) -> str:
        """The last ``last`` lines of its output."""
        return "\n".join(self.lines[-last:])

    def stop(self, grace_s: float = 30.0) -> int:
        """SIGINT, then SIGKILL if it has not stopped in ``grace_s``; its exit status."""
        return stop_process(self.proc, grace_s)

    def __enter__(self) -> ServiceProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
