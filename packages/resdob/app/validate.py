"""Checks of what the command line names on disk, shared by every command that writes there.

Numbers are checked where they are stored — each config dataclass's ``__post_init__``
(finite and in range, one line on failure) — so a flag and the same field read from a
file or a log are refused alike. What no dataclass holds, the output locations, is
checked here, once, before a command starts work: a clear one-line error (exit 2)
instead of a traceback half way through.
"""

from __future__ import annotations

import os
from pathlib import Path

from resdob.core import InvalidInputError

PSEUDO_FILESYSTEMS = ("/proc", "/sys", "/dev")
"""Kernel file systems no command writes results into."""


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def output_dir(path: Path, flag: str = "--out") -> Path:
    """``path`` if a command can create or reuse it as its output directory.

    Raises:
        InvalidInputError: It is an existing file, lies under a file or a kernel pseudo
            file system, or its nearest existing ancestor is not writable.
    """
    resolved = path.expanduser().resolve()
    if any(resolved == Path(p) or Path(p) in resolved.parents for p in PSEUDO_FILESYSTEMS):
        raise InvalidInputError(f"{flag} {path}: lies on a kernel pseudo file system; choose a normal directory")
    base = _first_existing(resolved)
    if not base.is_dir():
        what = "is a file" if base == resolved else f"lies under the file {base}"
        raise InvalidInputError(f"{flag} {path}: {what}; it must name a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InvalidInputError(f"{flag} {path}: {base} is not writable")
    return path
