"""A log file written one whole record at a time (docs/outputs.md: every output file stays
readable after a crash, a full disk or kill -9).

``RecordFile.write(record)`` puts the record's bytes in the file with unbuffered ``os.write``
calls (looping over short writes); when the disk fills or the device fails part way, the
file is cut back to the end of the previous record and the ``OSError`` is raised, so a reader
never sees half a record and nothing already written is lost.
"""

from __future__ import annotations

import os
from pathlib import Path


class RecordFile:
    """Unbuffered append-only file of whole records; text (``str``) or bytes records."""

    def __init__(self, path: str | Path, append: bool = False, encoding: str = "ascii") -> None:
        self.path = Path(path)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
        self._fd: int | None = os.open(self.path, flags, 0o644)
        self._encoding = encoding
        try:
            self._end = os.lseek(self._fd, 0, os.SEEK_END)
        except OSError:
            self._end = 0   # a character device (/dev/null, /dev/full)
        self.records = 0

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(self, record: str | bytes) -> int:
        if self._fd is None:
            raise ValueError(f"{self.path} is closed")
        fd = self._fd
        data = record.encode(self._encoding, "replace") if isinstance(record, str) else bytes(record)
        view = memoryview(data)
        start = self._end
        try:
            while view:
                n = os.write(fd, view)
                if n <= 0:
                    raise OSError(28, "no space left on device", str(self.path))
                view = view[n:]
        except OSError:
            self._cut(fd, start)
            raise
        self._end = start + len(data)
        self.records += 1
        return len(record)

    @staticmethod
    def _cut(fd: int, end: int) -> None:
        try:
            os.ftruncate(fd, end)
            os.lseek(fd, end, os.SEEK_SET)
        except OSError:
            pass  # a device cannot be truncated; nothing of the record reached a file

    def flush(self) -> None:
        """Nothing is buffered: every record is in the kernel when ``write`` returns."""

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


__all__ = ["RecordFile"]
