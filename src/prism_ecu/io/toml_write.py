"""A minimal TOML writer for prism-ecu's flat configuration (tables of scalars and number lists).

Python's tomllib only reads TOML; the configuration needs nothing beyond tables of strings,
booleans, numbers and lists of numbers, so a dozen lines beat another dependency.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"dump_toml: non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, Sequence):
        items = list(v)
        if not all(isinstance(x, int) and not isinstance(x, bool) for x in items):
            items = [float(x) if isinstance(x, int | float) and not isinstance(x, bool) else x
                     for x in items]  # numeric arrays stay homogeneous floats, as before
        return "[" + ", ".join(_value(x) for x in items) + "]"
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return _value(v.tolist())
    raise TypeError(f"dump_toml: cannot write {type(v).__name__}")


def dump_toml(sections: Mapping[str, Mapping[str, object]], header: str = "") -> str:
    """Render ``{table: {key: value}}`` as TOML text; ``header`` lines become comments."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    for table, keys in sections.items():
        if out:
            out.append("")
        out.append(f"[{table}]")
        out.extend(f"{k} = {_value(v)}" for k, v in keys.items())
    return "\n".join(out) + "\n"
