"""Text files as UTF-8 whatever the locale.

``Path.write_text`` and ``open(..., "w")`` encode with the locale's encoding, ASCII under
``LC_ALL=C`` with Python's UTF-8 mode off, where an em dash in report.md raised
UnicodeEncodeError half-way through the command. And a file name the locale could not
decode reaches Python as surrogate escapes (``résumé`` as ``r\\udcc3\\udca9sum...``),
which no UTF-8 encoder takes; written here as the bytes they stand for where those are
UTF-8 (the name as the user typed it), else as U+FFFD, so every file is valid UTF-8.
"""

from __future__ import annotations

from pathlib import Path


def utf8(text: str) -> bytes:
    """text as UTF-8 bytes, surrogate escapes resolved (module docstring)."""
    raw = text.encode("utf-8", "surrogateescape")
    return raw.decode("utf-8", "replace").encode("utf-8")


def write_utf8(path: Path, text: str) -> None:
    Path(path).write_bytes(utf8(text))


def read_utf8(path: Path) -> str:
    """The text of a file vpbi wrote (UTF-8); UnicodeDecodeError (a ValueError) where it
    is not UTF-8."""
    return Path(path).read_bytes().decode("utf-8")
