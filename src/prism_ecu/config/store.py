"""Atomic persistence of the configuration: the file on disk is always the old or the new one.

Save = keep the current good file as ``<name>.bak`` (itself written atomically), then write the
new text to a temporary file in the same folder, flush + fsync, rename it over the target and
fsync the folder. Load = the primary file if it parses and validates, else the ``.bak`` with a
message saying why; which one was used is recorded. Rules in docs/config_protocol.md.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from prism_ecu.config.model import (
    Config,
    ConfigError,
    config_to_dict,
    load_config,
    parse_config,
)
from prism_ecu.io.toml_write import dump_toml, update_toml

BACKUP_SUFFIX = ".bak"
TEMP_PREFIX = "."  # temporary files: .<name>.<random>.tmp in the target's folder
TEMP_SUFFIX = ".tmp"
SAVE_HEADER = "prism-ecu configuration, written by the ECU (atomic save; previous copy in .bak)"


class StoreError(RuntimeError):
    """Neither the configuration file nor its backup could be used, or a save failed."""


class LoadSource(Enum):
    """Which file a configuration came from."""

    PRIMARY = "primary"
    BACKUP = "backup"


@dataclass(frozen=True)
class LoadResult:
    """The configuration loaded at start, where it came from, and why the primary was refused."""

    config: Config
    source: LoadSource
    path: Path
    problems: tuple[str, ...] = ()

    @property
    def from_backup(self) -> bool:
        """True if the primary file was refused and the backup used."""
        return self.source is LoadSource.BACKUP


def _is_int_list(v: Any) -> bool:
    return (isinstance(v, list | tuple) and bool(v)
            and all(isinstance(x, int) and not isinstance(x, bool) for x in v))


def render_toml(sections: Mapping[str, Any], header: str = "") -> str:
    """TOML text of ``{table: {key: value}}`` that reads back to the same values (a list of
    tables is written as an array of tables, ``[[poi]]``).

    Uses :func:`dump_toml`, except for lists of integers (``address_range``), which dump_toml
    writes as floats and the model would then refuse.
    """
    lines = dump_toml({}, header).rstrip("\n").splitlines() if header else []
    for table, value in sections.items():
        for keys in value if isinstance(value, list) else [value]:  # list: array of tables
            if lines:
                lines.append("")
            lines.append(f"[[{table}]]" if isinstance(value, list) else f"[{table}]")
            lines += _key_lines(table, keys)
    return "\n".join(lines) + "\n"


def _key_lines(table: str, keys: Mapping[str, Any]) -> list[str]:
    """``key = value`` lines of one table."""
    lines = []
    for k, v in keys.items():
        if _is_int_list(v):
            lines.append(f"{k} = [{', '.join(str(x) for x in v)}]")
        else:
            lines.append(dump_toml({table: {k: v}}).splitlines()[1])
    return lines


def config_toml(config: Config, hidden: frozenset[str] = frozenset(), header: str = "") -> str:
    """The canonical TOML of ``config`` without the ``hidden`` sections."""
    sections = {k: v for k, v in config_to_dict(config).items() if k not in hidden}
    return render_toml(sections, header)


def _fsync_dir(folder: Path) -> None:
    """Make a rename durable (POSIX: the folder entry is data of the folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # platforms without directory fds (Windows): rename is the best there is
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` so that it is never seen half-written."""
    folder = path.parent
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f"{TEMP_PREFIX}{path.name}.",
                               suffix=TEMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


class ConfigStore:
    """The configuration file of one ECU and its last good copy."""

    def __init__(self, path: str | Path, header: str = SAVE_HEADER) -> None:
        self.path = Path(path)
        self.backup_path = self.path.with_name(self.path.name + BACKUP_SUFFIX)
        self.header = header

    @staticmethod
    def _read(path: Path) -> Config:
        """Parse and validate one file; ConfigError (naming the file) if it is unusable."""
        try:
            return load_config(path)
        except UnicodeDecodeError:
            raise ConfigError(f"{path}: not UTF-8 text") from None

    def _valid(self, path: Path) -> Config | None:
        try:
            return self._read(path)
        except ConfigError:
            return None

    def save(self, config: Config) -> Path:
        """Write ``config`` atomically; the file it replaces (if valid) becomes the backup.
        Returns the absolute path written (the SAVE reply tells the tool).

        Raises :class:`StoreError` (the previous files are then untouched).
        """
        text = config_toml(config, header=self.header)
        try:
            previous = self._valid(self.path) if self.path.exists() else None
            if previous is not None:
                old = self.path.read_bytes()
                old_text = old.decode("utf-8")
                if old_text != config_toml(previous, header=self.header):  # hand-kept layout
                    text = self._styled(old_text, config) or text
                atomic_write_bytes(self.backup_path, old)
            atomic_write_bytes(self.path, text.encode("utf-8"))
        except OSError as exc:
            raise StoreError(f"{self.path}: save failed ({exc.strerror or exc})") from None
        return self.path.absolute()

    @staticmethod
    def _styled(old_text: str, config: Config) -> str | None:
        """``config`` written into the layout of the file it replaces (comments, order, blank
        lines kept), or None if that text would not read back as exactly ``config``."""
        from tomlkit.exceptions import TOMLKitError

        try:
            text = update_toml(old_text, config_to_dict(config))
            same = parse_config(tomllib.loads(text)) == config
        except (TOMLKitError, tomllib.TOMLDecodeError, ConfigError, TypeError, ValueError):
            return None
        return text if same else None

    def load(self) -> LoadResult:
        """The primary file if valid, else the backup; :class:`StoreError` if neither is.

        Leftover temporary files of an interrupted save are removed.
        """
        self._remove_leftovers()
        problems: list[str] = []
        for path, source in ((self.path, LoadSource.PRIMARY), (self.backup_path,
                                                               LoadSource.BACKUP)):
            if not path.exists():
                problems.append(f"{path}: missing")
                continue
            try:
                config = self._read(path)
            except ConfigError as exc:
                problems.append(f"{exc} — refused")
                continue
            if source is LoadSource.BACKUP:
                problems.append(f"using the last good copy {path}")
            return LoadResult(config, source, path, tuple(problems))
        raise StoreError("no usable configuration: " + "; ".join(problems))

    def _remove_leftovers(self) -> None:
        pattern = f"{TEMP_PREFIX}{self.path.name}.*{TEMP_SUFFIX}"
        for leftover in self.path.parent.glob(pattern):
            with contextlib.suppress(OSError):
                leftover.unlink()
