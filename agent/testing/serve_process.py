"""``python -m agent.serve`` as a child process, as an operator starts it: its output collected line by line, ready
when it prints the URL of its orders, stopped with SIGINT as Ctrl-C stops it (tests, benches)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

from sitl_bridge.testing.process import stop_process

ROOT = Path(__file__).resolve().parents[2]
"""The repository's root (the service runs there)."""


class ServiceProcess:
    """``python -u -m agent.serve --http 127.0.0.1:0 ARGS`` in the repository's root, in a process group of its own
    (as a service manager starts it: ``os.killpg(proc.pid, ...)`` signals it and its embedded bridge together),
    stdout and stderr in ``lines``; ``url`` is the service's root (``http://127.0.0.1:PORT``, its orders under
    ``/orders``) once ``ready`` is set."""

    def __init__(self, *args: str, module: str = "agent.serve"):
        """``module``: ``agent.serve``, or ``agent.dispatch`` (a fleet's dispatcher, with the same API)."""
        self.lines: list[str] = []
        self.url: str | None = None
        self.ready = threading.Event()
        self.proc = subprocess.Popen([sys.executable, "-u", "-m", module, "--http", "127.0.0.1:0", *args],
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

    def call(self, method: str, path: str, body=None, raw: bytes | None = None,
             token: str | None = None) -> tuple[int, dict]:
        """(HTTP status, JSON answer) of ``method path`` with ``body`` as JSON (or the bytes ``raw``), with the bearer
        ``token`` if given."""
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        headers = {"Content-Type": "application/json", **({"Authorization": f"Bearer {token}"} if token else {})}
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    def orders(self) -> list[dict]:
        """Every order (``GET /orders``)."""
        return self.call("GET", "/orders")[1]["orders"]

    def wait_for(self, cond, timeout_s: float, what: str):
        """``cond()``'s first true value, asked every 0.2 s; AssertionError (with the service's output) if it exits
        or ``timeout_s`` pass first."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            got = cond()
            if got:
                return got
            assert self.proc.poll() is None, f"agent.serve exited with {self.proc.returncode}:\n{self.output()}"
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {what}:\n{self.output()}")

    def stop(self, grace_s: float = 30.0) -> int:
        """SIGINT, then SIGKILL if it has not stopped in ``grace_s``; its exit status."""
        return stop_process(self.proc, grace_s)

    def __enter__(self) -> ServiceProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def first_state_event(url: str, token: str | None = None) -> tuple[dict, dict]:
    """(the response's headers, the first ``state`` event's data) of ``GET URL/events`` (``agent.page``'s stream)."""
    req = urllib.request.Request(url + "/events", headers={"Authorization": f"Bearer {token}"} if token else {})
    with urllib.request.urlopen(req, timeout=10) as r:
        lines: list[str] = []
        while not (lines and lines[-1].startswith("data: ")):
            lines.append(r.readline().decode().rstrip("\n"))
        return dict(r.headers), json.loads(lines[-1][len("data: "):])
