"""Command-line ``KEY=VALUE`` arguments with TOML-typed values (numbers, strings, lists)."""

from __future__ import annotations

import tomllib
from typing import Any


def parse_value(raw: str) -> Any:
    """A TOML value (``0.5``, ``"latest"``, ``[0, 0, 1]``, ``true``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw.strip()


def parse_assignment(item: str) -> tuple[str, Any]:
    """``"key=value"`` → ``("key", value)``; raises ValueError without an ``=``."""
    key, sep, raw = item.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"{item!r}: expected KEY=VALUE")
    return key.strip(), parse_value(raw)
