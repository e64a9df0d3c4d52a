"""The logs' files and folders, never readable or writable by other users (issue 17, must 10):
a log file is created 0640 and a log folder 0750, whatever the umask leaves (a umask can only
take more away). A log records the config, the model and every command: other users have no
business reading it, and none at all writing it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

#: Mode of a new log folder: the owner's, and the group may read and enter it.
DIR_MODE = 0o750
#: Mode of a new log file: the owner writes, the group may read.
FILE_MODE = 0o640


def make_dirs(d: Path) -> None:
    """Create `d` and its missing parents with `DIR_MODE` (`mkdir -p`, but `Path.mkdir`'s
    parents get the umask's mode); folders that exist are left as they are.
    `NotADirectoryError` if `d` is something else."""
    missing = []
    p = d
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    for m in reversed(missing):
        try:
            m.mkdir(mode=DIR_MODE)
        except FileExistsError:
            pass  # made just now by someone else: checked below like any existing one
    if not d.is_dir():
        raise NotADirectoryError(f"{d} is not a directory")


def create_file(path: Path) -> IO[bytes]:
    """A new file at `path` with `FILE_MODE`, open for writing; `FileExistsError` if anything
    (a symbolic link too) is there already."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, FILE_MODE)
    return os.fdopen(fd, "wb")
