"""Open the files of an asset folder safely: contained, without following links, one version.

:class:`AssetDir` holds the asset folder open by descriptor from the moment an asset is
opened, and opens every file relative to that descriptor, one path component at a time with
``O_NOFOLLOW``. So

- a name from the manifest never reaches outside the folder (``..``, absolute paths and NUL
  bytes are refused before they become paths, and a symbolic link anywhere on the way is
  refused rather than followed, which also ends link loops);
- a reader reads one version of an asset: when a writer swaps a new asset into place while
  a reader has the old one open, the reader keeps reading the folder it opened (the old
  version), never a mix. The reader holds a shared lock on that folder, and the writer
  sets a locked old version aside (``.NAME.old-*``, deleted by a later write once no reader
  holds it) instead of deleting it. Should it still be deleted under the reader (a reader
  that had not yet taken its lock), reading fails with an ``lfplay.Error`` that says so.

Video files, which are read through their whole life, are pinned as open files
(:meth:`AssetDir.pin`) so they stay readable even once the old version is deleted.
"""

from __future__ import annotations

import errno
import io
import os
import stat
import threading
import weakref
from pathlib import Path

import lfplay.validate as V
from lfplay.errors import Error

_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_FILE_FLAGS = os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0)
SUPPORTED = _NOFOLLOW != 0 and os.open in getattr(os, "supports_dir_fd", set())


class AssetDir:
    """An asset folder held open by descriptor; files inside are opened relative to it.

    Args:
        root: the folder (a link to it, given by the user, is followed once, here).
    """

    def __init__(self, root):
        self.root = Path(root)
        self.fd = None
        if not SUPPORTED:  # no O_NOFOLLOW / dir_fd (not Linux or macOS): plain paths, still contained
            return
        try:
            self.fd = os.open(self.root, _DIR_FLAGS)
        except FileNotFoundError:
            raise Error(f"{self.root}: asset folder not found") from None
        except NotADirectoryError:
            raise Error(f"{self.root}: not a folder (an asset is a folder with lightfield.json)") from None
        except OSError as e:
            raise Error(f"{self.root}: cannot open ({e.strerror})") from None
        self._close = weakref.finalize(self, os.close, self.fd)
        try:  # a shared lock: a writer replacing this asset keeps this version until it is closed
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except (ImportError, OSError):
            pass

    def close(self) -> None:
        if self.fd is not None:
            self._close()
            self.fd = None

    # ------------------------------------------------------------------------ names
    def path(self, rel, where: str) -> Path:
        """The path of ``rel`` inside the folder (checked: relative, no ``..``), for messages."""
        return self.root / V.relative_path(rel, where)

    def open_fd(self, rel, where: str) -> int:
        """A read-only descriptor of the regular file ``rel``; Error naming ``where`` otherwise."""
        rel = V.relative_path(rel, where)
        if self.fd is None:
            return self._open_plain(rel, where)
        parts = rel.split("/")
        cur = self.fd
        opened = []
        try:
            for i, part in enumerate(parts):
                last = i == len(parts) - 1
                try:
                    fd = os.open(part, (_FILE_FLAGS if last else _DIR_FLAGS) | _NOFOLLOW, dir_fd=cur)
                except OSError as e:
                    raise self._why(e, rel, "/".join(parts[: i + 1]), where) from None
                opened.append(fd)
                cur = fd
            fd = opened.pop()
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                os.close(fd)
                raise Error(f"{where}: {rel!r} is not a regular file")
            os.set_blocking(fd, True)
            return fd
        finally:
            for fd in opened:
                os.close(fd)

    def _why(self, e: OSError, rel: str, upto: str, where: str) -> Error:
        if e.errno in (errno.ELOOP, errno.EMLINK) or (e.errno == errno.ENOTDIR and self._is_link(upto)):
            return Error(f"{where}: {upto!r} is a symbolic link; lfplay does not follow links inside an asset "
                         f"(copy the file into {self.root})")
        if e.errno == errno.ENOENT:
            if self.fd is not None and os.fstat(self.fd).st_nlink == 0:
                return Error(f"{self.root}: the asset was replaced or deleted while it was open; open it again")
            return Error(f"{where}: file {rel!r} not found in {self.root}")
        if e.errno == errno.ENOTDIR:
            return Error(f"{where}: {upto!r} in {rel!r} is not a folder")
        if e.errno == errno.EISDIR:
            return Error(f"{where}: {rel!r} is a folder, expected a file")
        return Error(f"{where}: cannot open {rel!r} ({e.strerror})")

    def _is_link(self, upto: str) -> bool:
        try:
            return stat.S_ISLNK(os.stat(upto, dir_fd=self.fd, follow_symlinks=False).st_mode)
        except OSError:
            return False

    def _open_plain(self, rel: str, where: str) -> int:
        p = self.root / rel
        if p.is_symlink() or any(q.is_symlink() for q in p.parents if self.root in q.parents):
            raise Error(f"{where}: {rel!r} is a symbolic link; lfplay does not follow links inside an asset")
        try:
            fd = os.open(p, os.O_RDONLY)
        except FileNotFoundError:
            raise Error(f"{where}: file {rel!r} not found in {self.root}") from None
        except OSError as e:
            raise Error(f"{where}: cannot open {rel!r} ({e.strerror})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise Error(f"{where}: {rel!r} is not a regular file")
        return fd

    # ------------------------------------------------------------------------ reading
    def size(self, rel, where: str) -> int:
        """Size in bytes of the regular file ``rel`` (checks that it exists and is contained)."""
        fd = self.open_fd(rel, where)
        try:
            return os.fstat(fd).st_size
        finally:
            os.close(fd)

    def open(self, rel, where: str):
        """A binary file object for reading ``rel`` (close it, or use ``with``)."""
        return os.fdopen(self.open_fd(rel, where), "rb")

    def read_bytes(self, rel, where: str, limit: int | None = None) -> bytes:
        """The whole file, refused (Error) when larger than ``limit`` bytes."""
        with self.open(rel, where) as f:
            n = os.fstat(f.fileno()).st_size
            if limit is not None and n > limit:
                from lfplay import limits

                limits.check("file_bytes", n, f"{where}: {rel!r} file size")
            return f.read() if limit is None else f.read(limit + 1)

    def pin(self, rel, where: str) -> PinnedFile:
        """Keep ``rel`` open for the life of the asset; ``PinnedFile.open()`` gives independent readers."""
        return PinnedFile(self.open_fd(rel, where), self.root / rel)


class PinnedFile:
    """A file held open by descriptor; each :meth:`open` is an independent buffered reader
    (its own position, ``os.pread`` underneath), so several decoders can share one file."""

    def __init__(self, fd: int, path: Path):
        self.fd = fd
        self.path = path
        self._close = weakref.finalize(self, os.close, fd)

    def open(self):
        return io.BufferedReader(_PreadRaw(self), buffer_size=1 << 16)

    def close(self) -> None:
        self._close()

    def __fspath__(self) -> str:  # messages and tools that want a name
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)


class _PreadRaw(io.RawIOBase):
    def __init__(self, pinned: PinnedFile):
        self._p = pinned  # keeps the descriptor alive while this reader lives
        self._pos = 0
        self._lock = threading.Lock()

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        with self._lock:
            data = os.pread(self._p.fd, len(b), self._pos)
            n = len(data)
            b[:n] = data
            self._pos += n
            return n

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        with self._lock:
            base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos}.get(whence)
            if base is None:
                base = os.fstat(self._p.fd).st_size
            self._pos = max(0, base + offset)
            return self._pos

    def tell(self) -> int:
        return self._pos
