"""``python -m sitl_bridge serve`` as a child process, as a user starts it: its output collected line by line,
ready when it prints its ready line, stopped with SIGINT as Ctrl-C stops it (tests, benches)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from sitl_bridge.ports import bind_ports, free_udp_ports

ROOT = Path(__file__).resolve().parents[2]
"""The repository's root (``serve`` runs there)."""


def serve_ports(tries: int = 50) -> tuple[int, int, int]:
    """Offboard, GCS and camera ports for ``serve`` whose derived bind ports are free as well."""
    for _ in range(tries):
        off, gcs, cam = free_udp_ports(3)
        binds = bind_ports(off, gcs)
        if max(binds) > 65535:
            continue
        socks = []
        try:
            for port in binds:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return off, gcs, cam
    raise RuntimeError(f"no free set of UDP ports for sitl_bridge serve in {tries} tries")


def stop_process(proc: subprocess.Popen, grace_s: float) -> int:
    """Stop a child as Ctrl-C would (SIGINT), then with SIGKILL if it has not exited within ``grace_s``; its
    exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode


class ServeProcess:
    """``python -m sitl_bridge serve ARGS`` in the repository's root, stdout and stderr in ``lines``; its flight logs
    in a temporary folder, ``log_dir`` (removed when it stops), unless ARGS give ``--log-dir``.

    ``env`` adds to (or, with a None value, removes from) this process's environment."""

    def __init__(self, *args: str, env: dict[str, str | None] | None = None):
        self.lines: list[str] = []
        self._own_logs = not any(a == "--log-dir" or a.startswith("--log-dir=") for a in args)
        self.log_dir = Path(tempfile.mkdtemp(prefix="sitl_bridge_logs_")) if self._own_logs else None
        if self._own_logs:
            args = (*args, "--log-dir", str(self.log_dir))
        self.ready = threading.Event()
        environ = {**os.environ, "PYTHONUNBUFFERED": "1"}
        for name, value in (env or {}).items():
            if value is None:
                environ.pop(name, None)
            else:
                environ[name] = value
        self.proc = subprocess.Popen([sys.executable, "-m", "sitl_bridge", "serve", *args], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=environ)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith("sitl_bridge ready"):
                self.ready.set()

    def output(self) -> str:
        return "\n".join(self.lines)

    def stop(self) -> int:
        """SIGINT, then SIGKILL if it has not stopped in 10 s; its exit status."""
        stop_process(self.proc, 10.0)
        self._reader.join(5.0)
        if self._own_logs:
            shutil.rmtree(self.log_dir, ignore_errors=True)
        return self.proc.returncode

    def __enter__(self) -> ServeProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
