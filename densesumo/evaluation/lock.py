"""An exclusive lock on a folder a command writes (an evaluation's ``--out``, a training run, a recording, an
MPC sweep): two runs appending to one ``episodes.csv`` would count every episode twice. The lock is an OS
advisory lock (``fcntl.flock``) on ``<folder>/.lock``; it goes with the process, so a killed run never leaves
a stale lock behind. The file holds the holder's pid."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from densesumo.errors import UserError


class FolderLock:
    """The lock of ``folder`` for ``command``; a second holder is refused with one line naming the first's pid
    and the option that chose the folder."""

    def __init__(self, folder: Path, command: str = "densesumo evaluate", option: str = "--out") -> None:
        self.path = Path(folder) / ".lock"
        self.command, self.option = command, option
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise UserError(f"{self.path.parent} is being written by another {self.command} (pid {holder}); "
                            f"wait for it to finish or choose another {self.option}") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the lock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
