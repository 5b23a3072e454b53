"""Writers that never leave a half-written file: each goes through a temporary name that
is renamed over the target once complete (the rename is atomic on one file system)."""

from __future__ import annotations

import json
from pathlib import Path


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file, so a crash leaves no half file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def write_text_atomic(path: Path, text: str) -> None:
    """UTF-8 ``text`` to ``path``, atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, doc: dict) -> None:
    """``doc`` as indented JSON to ``path``, atomically."""
    write_text_atomic(path, json.dumps(doc, indent=2) + "\n")

