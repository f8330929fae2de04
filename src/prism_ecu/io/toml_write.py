"""A minimal TOML writer for prism-ecu's flat configuration (tables of scalars and number lists).

Python's tomllib only reads TOML; the configuration needs nothing beyond tables of strings,
booleans, numbers and lists of numbers, so a dozen lines beat another dependency.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any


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


def update_toml(old_text: str, sections: Mapping[str, Any]) -> str:
    """``old_text`` with its values replaced by ``sections``, keeping its comments, order and
    layout (tomlkit, a style-preserving TOML library): changed values keep their inline comment,
    keys no longer present are removed, new keys and tables are appended. Raises
    ``tomlkit.exceptions.ParseError`` if ``old_text`` is not TOML."""
    import tomlkit
    from tomlkit.items import Item, Table

    doc = tomlkit.parse(old_text)
    for name in [k for k in doc if k not in sections]:
        del doc[name]
    for name, keys in sections.items():
        if isinstance(keys, list):  # an array of tables ([[poi]]): rewritten whole
            if name in doc:
                del doc[name]
            aot = tomlkit.aot()
            for entry in keys:
                t = tomlkit.table()
                for k, v in entry.items():
                    t[k] = list(v) if isinstance(v, tuple) else v
                aot.append(t)
            doc[name] = aot
            continue
        table = doc.get(name)
        if not isinstance(table, Table):
            if name in doc:
                del doc[name]
            doc[name] = table = tomlkit.table()
        for key in [k for k in table if k not in keys]:
            del table[key]
        for key, value in keys.items():
            plain = value.tolist() if hasattr(value, "tolist") else value
            plain = list(plain) if isinstance(plain, tuple) else plain
            old = table.get(key)
            if old is not None and _unwrap(old) == plain:
                continue
            new = tomlkit.item(plain)
            if isinstance(old, Item):
                new.trivia.comment_ws = old.trivia.comment_ws
                new.trivia.comment = old.trivia.comment
            table[key] = new
    return tomlkit.dumps(doc)


def _unwrap(v: object) -> object:
    return v.unwrap() if hasattr(v, "unwrap") else v
