"""A bag writer on a disk that fills up: the ENOSPC the kernel gives, without a real full disk."""
from __future__ import annotations

import errno
import io
import os
from pathlib import Path

from ellipsoid_nav.bag import BagWriter


class QuotaFile(io.FileIO):
    """A file on a disk with ``room`` bytes left: writes what fits, then fails like the kernel."""

    def __init__(self, path: Path, room: int) -> None:
        super().__init__(path, 'wb')
        self.room = room

    def write(self, data) -> int:
        """Write what fits; raise ENOSPC once nothing does."""
        if self.room <= 0 and len(data) > 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written = super().write(bytes(data[:self.room]))
        self.room -= written
        return written


class WriterOnAFullDisk(BagWriter):
    """A ``BagWriter`` whose MCAP stream has only ``room`` bytes of disk."""

    def __init__(self, bag_dir: Path, room: int, **options) -> None:
        self.room = room
        super().__init__(bag_dir, **options)

    def _open_stream(self, path: Path) -> io.BufferedWriter:
        return io.BufferedWriter(QuotaFile(path, self.room))
