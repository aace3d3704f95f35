"""numba's on-disk cache of the compiled kernels, stamped with the whole core package.

numba keys a cached function on its own source file only. The kernels inline helpers
from other modules of this package (core/modes.py's shape recurrences into core/lanes.py
and core/newmark.py, newmark's road look-up into lanes, ...), so after an update that
changes only a helper's file (``git pull`` on an editable install) numba would go on
loading machine code built from the old helper: wrong numbers, silently. Here every
cached function of vpbi_cli.core is stamped with a hash of all of the package's source
files instead, so any change to them compiles the kernels afresh (once: about 15 s for
the lane kernel, 25 s more for the general kernel where a run needs it).
Installed by importing this module, which vpbi_cli/core/__init__.py does before any
kernel is defined (numba picks a function's cache locator when it is decorated).
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from numba.core import caching

CORE = Path(__file__).resolve().parent


def core_files(root: Path = CORE) -> list[Path]:
    """The package's Python sources, in a fixed order (regular files only: an editor's
    lock link such as .#modes.py is not a source)."""
    return sorted(p for p in root.rglob("*.py")
                  if "__pycache__" not in p.parts and p.is_file())


def core_stamp(root: Path = CORE) -> str:
    """SHA-256 over the relative path and content of every source file under root."""
    files = []
    for p in core_files(root):
        try:
            st = os.stat(p)
        except OSError:  # gone since it was listed
            continue
        files.append((str(p), st.st_mtime_ns, st.st_size))
    return _stamp(str(root), tuple(files))


@functools.lru_cache(maxsize=8)
def _stamp(root: str, files: tuple) -> str:
    """(Memoised on the files' mtimes and sizes: hashed again only when one changes.)"""
    h = hashlib.sha256()
    for path, _, _ in files:
        h.update(os.path.relpath(path, root).encode())
        h.update(b"\0")
        try:
            h.update(Path(path).read_bytes())
        except OSError:
            h.update(b"(unreadable)")
        h.update(b"\0")
    return h.hexdigest()


def _in_core(py_file: str) -> bool:
    try:
        return Path(py_file).resolve().is_relative_to(CORE)
    except OSError:
        return False


@functools.lru_cache(maxsize=1)
def process_stamp() -> str:
    """core_stamp() of the package as this process imported it, worked out once: numba asks
    for it at every cached function's decoration and cache load and save (listing and
    stat-ing the files took 0.7 ms a time, some 60 ms of every start), and the machine code
    this process compiles is built from the sources it imported, so the stamp read at its
    first use is the one to save it under (sources edited since would be the wrong one)."""
    return core_stamp()


class _CoreStamp:
    """Source stamp of a cached function of vpbi_cli.core: the whole package's."""

    def get_source_stamp(self):
        return process_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _in_core(py_file):
            return None
        return super().from_function(py_func, py_file)


def _numba_class(name: str):
    """numba's locator class of that name (numba < 0.62 spells it with a leading _)."""
    return getattr(caching, name, None) or getattr(caching, "_" + name)


class CoreUserProvidedLocator(_CoreStamp, _numba_class("UserProvidedCacheLocator")):
    """NUMBA_CACHE_DIR set: numba's own folder layout there, the package stamp."""


class CoreInTreeLocator(_CoreStamp, _numba_class("InTreeCacheLocator")):
    """The package's __pycache__ folders, the package stamp."""


class CoreUserWideLocator(_CoreStamp, _numba_class("UserWideCacheLocator")):
    """A read-only install: numba's user-wide cache folder, the package stamp."""


def install() -> None:
    """Put the three locators first in numba's list, in numba's own order (once). (An
    install from a zip file, or NUMBA_CACHE_LOCATOR_CLASSES set, keeps numba's own.)"""
    classes = _numba_class("CacheImpl")._locator_classes
    ours = [CoreUserProvidedLocator, CoreInTreeLocator, CoreUserWideLocator]
    classes[:] = ours + [c for c in classes if c not in ours]


install()
