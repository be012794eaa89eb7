"""A child process where ``import torch`` fails, as on a companion computer without it (tests and benches)."""

from __future__ import annotations

import os
from pathlib import Path

MESSAGE = "torch is not installed here (agent.testing.no_torch)"


def environ_without_torch(folder: str | Path, base: dict[str, str] | None = None) -> dict[str, str]:
    """``base`` (default ``os.environ``) with a package ``torch`` made in ``folder`` put first on ``PYTHONPATH``,
    whose import raises ImportError: a process started with it cannot import the real one."""
    package = Path(folder) / "torch"
    package.mkdir(parents=True, exist_ok=True)
    (package / "__init__.py").write_text(f"raise ImportError({MESSAGE!r})\n")
    env = dict(os.environ if base is None else base)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(folder), env.get("PYTHONPATH")]))
    return env
