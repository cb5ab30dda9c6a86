"""A file out of a Debian package (`.deb`) in pure Python, with no dpkg: a `.deb` is an `ar` archive
whose `data.tar.*` member holds the installed files (deb(5)). Used to read game art out of
Debian's `0ad-data` on any system that has the file (`reinead.world.zeroad`).
"""

from __future__ import annotations

import io
import shutil
import tarfile
from pathlib import Path
from typing import BinaryIO

from reinead.errors import AssetError

AR_MAGIC = b"!<arch>\n"
AR_HEADER = 60
"""An ar member's header: name (16 bytes), mtime, owner, group, mode, size (10, decimal), "`\\n"."""
DATA_MEMBERS = ("data.tar.xz", "data.tar.gz", "data.tar.bz2", "data.tar")
"""The data members Python's tarfile reads (zstd-compressed packages are refused by name)."""


class _Member(io.RawIOBase):
    """`size` bytes of `stream` from where it stands: one ar member, read as a file of its own."""

    def __init__(self, stream: BinaryIO, size: int) -> None:
        self._stream, self._left = stream, size

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        count = self._stream.readinto(memoryview(buffer)[:min(len(buffer), self._left)])
        self._left -= count
        return count


def _data_member(stream: BinaryIO, deb: Path) -> tuple[str, int]:
    """Move `stream` to the start of the package's data member; its name and size."""
    if stream.read(len(AR_MAGIC)) != AR_MAGIC:
        raise AssetError(f"{deb} is not a Debian package (no ar archive header)")
    names = []
    while len(header := stream.read(AR_HEADER)) == AR_HEADER:
        name, size_field = header[:16].decode("ascii", "replace").strip().rstrip("/"), header[48:58].strip()
        if not size_field.isdigit():
            raise AssetError(f"{deb} is not a whole Debian package: the ar header of {name!r} has no size")
        size = int(size_field)
        if name in DATA_MEMBERS:
            return name, size
        names.append(name)
        stream.seek(size + size % 2, io.SEEK_CUR)  # members are padded to an even length
    raise AssetError(f"{deb} holds no data member readable here ({', '.join(DATA_MEMBERS)}); it has "
                     f"{', '.join(names) or 'none'}")


def extract_file(deb: Path, suffix: str, destination: Path) -> Path:
    """Copy the package's one installed file whose path ends with `suffix` to `destination`,
    streaming the compressed data member once (a file of gigabytes never sits in memory)."""
    if not deb.is_file():
        raise AssetError(f"Debian package {deb} does not exist")
    with deb.open("rb") as stream:
        _, size = _data_member(stream, deb)
        with tarfile.open(fileobj=io.BufferedReader(_Member(stream, size)), mode="r|*") as archive:
            for member in archive:
                if member.isfile() and member.name.endswith(suffix):
                    with archive.extractfile(member) as source, destination.open("wb") as target:
                        shutil.copyfileobj(source, target, 1 << 20)
                    return destination
    raise AssetError(f"{deb} installs no file ending with {suffix}")
