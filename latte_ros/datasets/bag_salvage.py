"""Bags a recorder never closed: read every message it wrote completely, and say what was lost.

A ``ros2 bag record`` that was killed (or lost power) leaves its storage file without the
index at the end, and often its folder without ``metadata.yaml``. ``ros2 bag reindex`` or
``mcap recover`` repair such a bag into a copy; here it is read in place instead:

- a folder without ``metadata.yaml`` is read from its storage files (``*.mcap``, ``*.db3``)
  in split order;
- an MCAP file without its footer is read record by record up to the last whole record; the
  partly written record after it (at most one chunk) is the only loss, and is logged.
"""

from __future__ import annotations

import io
import logging
import re
import struct
from pathlib import Path

from rosbags.rosbag2.storage_mcap import McapReader

LOG = logging.getLogger(__name__)
MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_OPS = range(0x01, 0x11)  # header .. data end; anything else is not an MCAP record
FOOTER_OP, DATA_END_OP = 0x02, 0x0F
RECORD_HEAD = struct.Struct("<BQ")  # opcode, content length in bytes
STORAGE_SUFFIXES = (".mcap", ".db3")
_warned: set[tuple] = set()  # a bag is opened more than once a run (index, then frames): say it once


def _warn_once(key: tuple, message: str, *args) -> None:
    if key not in _warned:
        _warned.add(key)
        LOG.warning(message, *args)


def mcap_is_closed(path: Path) -> bool:
    """True when an MCAP file ends in its closing magic (the writer finished it)."""
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with path.open("rb") as file:
        file.seek(-len(MCAP_MAGIC), io.SEEK_END)
        return file.read() == MCAP_MAGIC


def whole_records_end(file, size_bytes: int) -> int:
    """Offset just after the last whole top-level record of an unclosed MCAP file."""
    position = len(MCAP_MAGIC)
    while position + RECORD_HEAD.size <= size_bytes:
        file.seek(position)
        op, length = RECORD_HEAD.unpack(file.read(RECORD_HEAD.size))
        if op not in MCAP_OPS or op in (FOOTER_OP, DATA_END_OP):
            break  # garbage, or the start of a summary that was never finished
        if position + RECORD_HEAD.size + length > size_bytes:
            break  # the record the writer was writing when it stopped
        position += RECORD_HEAD.size + length
    return position


def _footer() -> bytes:
    """A footer pointing at no summary: readers then scan the data section."""
    return RECORD_HEAD.pack(FOOTER_OP, 20) + struct.pack("<QQI", 0, 0, 0) + MCAP_MAGIC


class _ClosedView(io.RawIOBase):
    """A file's first ``end`` bytes followed by ``tail``, as one read-only seekable file."""

    def __init__(self, path: Path, end: int, tail: bytes) -> None:
        self.file, self.end, self.tail = path.open("rb"), end, tail
        self.size, self.position = end + len(tail), 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self.position, io.SEEK_END: self.size}[whence]
        self.position = max(0, base + offset)
        return self.position

    def tell(self) -> int:
        return self.position

    def readinto(self, buffer) -> int:
        wanted = min(len(buffer), max(0, self.size - self.position))
        if self.position < self.end:
            self.file.seek(self.position)
            data = self.file.read(min(wanted, self.end - self.position))
        else:
            start = self.position - self.end
            data = self.tail[start:start + wanted]
        buffer[:len(data)] = data
        self.position += len(data)
        return len(data)

    def close(self) -> None:
        self.file.close()
        super().close()


class UnclosedMcapReader(McapReader):
    """rosbags' MCAP reader over the whole records of a file that lacks its footer."""

    def open(self) -> None:
        size = self.path.stat().st_size
        with self.path.open("rb") as file:
            end = whole_records_end(file, size)
        _warn_once((str(self.path), size), "%s: the recorder did not close this file (no MCAP footer); reading "
                   "its whole records, %d of %d bytes; the %d bytes after them were a partly written record",
                   self.path, end, size, size - end)
        self.bio = io.BufferedReader(_ClosedView(self.path, end, _footer()))
        self._open()

    def messages(self, connections, start=None, stop=None):
        # in file order: rosbags would stop at the first message logged out of time order
        return self.messages_scan(connections, start, stop)


def _split_index(path: Path) -> tuple[int, str]:
    match = re.search(r"_(\d+)$", path.stem)
    return (int(match.group(1)) if match else -1, path.name)


def storage_files(folder: Path) -> list[Path]:
    """A ROS 2 bag folder's storage files in split order (``name_0``, ``name_1``, ...)."""
    return sorted((p for p in folder.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file()), key=_split_index)


def reader_paths(path: Path) -> list[Path]:
    """What to hand rosbags for ``path``: the bag itself when it was closed, else its storage
    files (a folder without ``metadata.yaml``, or with an unclosed MCAP file in it)."""
    if not path.is_dir():
        return [path]
    files = storage_files(path)
    unclosed = [p for p in files if p.suffix == ".mcap" and not mcap_is_closed(p)]
    if (path / "metadata.yaml").is_file() and not unclosed:
        return [path]
    if files and not (path / "metadata.yaml").is_file():
        _warn_once((str(path),), "%s has no metadata.yaml (the recorder did not close it): reading %s directly",
                   path, ", ".join(p.name for p in files))
    return files or [path]


def salvage_unclosed(reader) -> None:
    """Swap rosbags' MCAP storage for ``UnclosedMcapReader`` where a file has no footer
    (``reader``: an AnyReader not yet opened)."""
    for sub in getattr(reader, "readers", []):
        storage = getattr(sub, "storage", None)
        if type(storage) is McapReader and not mcap_is_closed(Path(sub.path)):
            sub.storage = UnclosedMcapReader(sub.path)
