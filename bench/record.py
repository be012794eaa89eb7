"""The benchmarks' JSON records, written atomically (a reader, or a run killed half way, never sees half a file)."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_record(path: str | Path, record: dict, indent: int | None = None) -> Path:
    """Write ``record`` as JSON to ``path`` through a temporary file and a rename; the folders are made."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(record, indent=indent) + "\n")
    os.replace(tmp, path)
    return path
