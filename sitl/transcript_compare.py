"""Comparing two transcripts of :mod:`sitl.transcript` field by field."""

from __future__ import annotations


def flatten(tree: dict, prefix: str = "") -> dict[str, object]:
    """{"a.b.c": value} of a nested answer; keys starting with "_" are notes, not answers."""
    out: dict[str, object] = {}
    for key, value in tree.items():
        if key.startswith("_"):
            continue
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, path + "."))
        else:
            out[path] = value
    return out


def differences(golden: dict, got: dict, allowed: dict[str, str]) -> list[str]:
    """One line per field where ``got`` differs from ``golden`` (fields whose path starts
    with a key of ``allowed`` are skipped: the reason is the value)."""
    a, b = flatten(golden), flatten(got)
    lines = []
    for path in sorted(set(a) | set(b)):
        if any(path == k or path.startswith(k + ".") for k in allowed):
            continue
        if a.get(path, "<absent>") != b.get(path, "<absent>"):
            lines.append(f"{path}: real {a.get(path, '<absent>')!r}, "
                         f"built-in {b.get(path, '<absent>')!r}")
    return lines
