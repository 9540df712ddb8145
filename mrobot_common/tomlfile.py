"""Reading the project's TOML files with errors that name the file and the line.

Every configuration file (team files, world files, calibration files, study specs, key
files, layouts) is read through here, so a user sees one kind of message whatever the
file: ``team.toml:7: robot[1].model: unknown model 'roomba'``, ``world.toml:3: world file
is not UTF-8 text (byte 0xe9 at column 9); save it as UTF-8``.

    text, data = tomlfile.load(path, ConfigError, "team file")
    line = tomlfile.key_line(text, "robot", "model", index=1)
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

_HDR = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+|\"[^\"]*\")\s*=")
_TOML_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")
_TOML_AT = re.compile(r"\s*\(at line \d+, column \d+\)")


class TomlSyntaxError(ValueError):
    """A TOML syntax error: ``str()`` is tomllib's text, ``message`` the same without its
    position, ``line`` and ``column`` the position (1-based; None where tomllib gives none)."""

    def __init__(self, text: str):
        super().__init__(text)
        m = _TOML_LINE.search(text)
        self.line, self.column = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        self.message = _TOML_AT.sub("", text)


def read_text(path, error: type[Exception], what: str) -> str:
    """The file's UTF-8 text; ``error(message)`` for an unreadable or non-UTF-8 file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read {what}: {e.strerror or e}") from None
    return decode(data, path, error, what)


def decode(data: bytes, path, error: type[Exception], what: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise error(f"{path}:{line}: {what} is not UTF-8 text (byte 0x{data[e.start]:02x} "
                    f"at column {col}); save it as UTF-8") from None


def loads(text: str) -> dict:
    """TOML of ``text``; a syntax error raises :class:`TomlSyntaxError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise TomlSyntaxError(str(e)) from None


def parse(text: str, path, error: type[Exception], what: str) -> dict:
    """TOML of ``text``; a syntax error becomes ``error("path:line: what: TOML syntax error ...")``."""
    try:
        return loads(text)
    except TomlSyntaxError as e:
        pos = f"{path}:{e.line}" if e.line else str(path)
        raise error(f"{pos}: {what}: TOML syntax error: {e}") from None


def load(path, error: type[Exception], what: str) -> tuple[str, dict]:
    """Read, decode and parse a TOML file: ``(text, data)``."""
    text = read_text(path, error, what)
    return text, parse(text, path, error, what)


def key_line(text: str, table: str | None, key: str | None = None,
             index: int | None = None) -> int | None:
    """1-based line of ``key = ...`` in ``[table]`` (the ``index``-th ``[[table]]`` of an
    array of tables; sub-tables such as ``[robot.links]`` count with their parent), or of
    the table's header when ``key`` is None. ``table`` None or "" is the top level.
    None when not found."""
    table = table or ""
    counts: dict[str, int] = {}
    cur, cur_idx, header = "", None, None
    for n, line in enumerate(text.splitlines(), 1):
        m = _HDR.match(line)
        if m:
            name = m.group(2).replace('"', "").strip()
            if m.group(1) == "[[":
                counts[name] = counts.get(name, -1) + 1
                cur_idx = counts[name]
            else:
                root = name.split(".")[0]
                cur_idx = counts.get(root, 0) if root != name else 0
            cur = name
            if header is None and cur == table and (index is None or cur_idx == index):
                header = n
            continue
        if key is not None and cur == table and (index is None or cur_idx in (index, None)):
            k = _KEY.match(line)
            if k and k.group(1).strip('"') == key:
                return n
    return header if key is None else None


def position(path, text: str, table: str | None, key: str | None = None,
             index: int | None = None) -> str:
    """``path:line`` of the key (else of its table), or ``path`` when neither is found."""
    line = key_line(text, table, key, index) or (key_line(text, table, None, index)
                                                if table else None)
    return f"{path}:{line}" if line else str(path)
