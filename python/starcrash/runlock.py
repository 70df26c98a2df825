"""One run per folder: the lock file ``starcrash.lock`` (README, "One run per folder").

The protocol is the one of ``starcrash.x`` (``fortran/run_lock.c``), so the two entry points
exclude each other:

1. open ``starcrash.lock`` (``O_RDWR | O_CREAT``, 0644; not inherited by child processes);
2. ``flock(LOCK_EX | LOCK_NB)`` on it. Would block: another run holds it, refused with its
   holder line. Held: the descriptor and the path must name the same file (a run that just
   ended may have unlinked it between the open and the flock: then start again);
3. the holder line ``host=H pid=P started=ISO-8601 entry=E`` replaces the contents;
4. the lock is kept for the run; :meth:`RunLock.release` unlinks the file while still
   locked, then closes it. kill -9 leaves the file but no lock (the kernel drops it), so the
   next run takes over and notes the earlier holder.

Where ``flock`` is not available (ENOLCK, ENOSYS, EOPNOTSUPP: some network file systems), or
with ``STARCRASH_LOCK=hostpid`` (node-local locks: NFS mounted with ``nolock``, Lustre with
``localflock``), the holder line decides as well: a line of this host whose pid is alive, or
any line of another host (whose pid cannot be checked), refuses the run.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import time
from pathlib import Path

__all__ = ["LOCK_FILE", "FolderInUse", "RunLock"]

#: The lock file in the run folder.
LOCK_FILE = "starcrash.lock"


class FolderInUse(RuntimeError):
    """The folder is in use by another run (or its lock cannot be taken); one-line message."""


def _parse(line: str) -> tuple[str, int] | None:
    """(host, pid) of a holder line, None when it has none."""
    fields = dict(tok.split("=", 1) for tok in line.split() if "=" in tok)
    try:
        pid = int(fields["pid"])
    except (KeyError, ValueError):
        return None
    if "host" not in fields or pid <= 0:
        return None
    return fields["host"], pid


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_line(fd: int) -> str:
    data = os.pread(fd, 1023, 0)
    return data.decode(errors="replace").split("\n", 1)[0]


class RunLock:
    """The lock of a run folder, held from :meth:`acquire` to :meth:`release`.

    ``note`` (after acquire): a line for the log when an earlier run left the file behind
    (killed), '' otherwise.
    """

    def __init__(self, folder: str | os.PathLike[str], entry: str = "starcrash run") -> None:
        self.path = Path(folder) / LOCK_FILE
        self.entry = entry
        self.note = ""
        self._fd = -1

    def acquire(self) -> RunLock:
        """Take the lock or raise :class:`FolderInUse` (touching nothing when refused)."""
        if self._fd >= 0:
            return self
        host = socket.gethostname() or "unknown"
        hostpid = os.environ.get("STARCRASH_LOCK", "") == "hostpid"
        fd = -1
        os_lock = False
        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0),
                             0o644)
            except OSError as exc:
                raise FolderInUse(f"{LOCK_FILE}: cannot take the lock of this folder: cannot "
                                  f"open: {exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EINTR):
                    line = _read_line(fd)
                    os.close(fd)
                    raise FolderInUse(self._busy(line)) from None
                break  # no OS locks here: the host+pid check alone
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except OSError:
                same = False
            if same:
                os_lock = True
                break
            os.close(fd)  # unlinked by the run that held it: open the new one
            fd = -1
        if fd < 0:
            raise FolderInUse(f"{LOCK_FILE}: cannot take the lock of this folder: the lock file "
                              f"keeps being replaced")
        line = _read_line(fd)
        holder = _parse(line) if (not os_lock or hostpid) else None
        if holder is not None:
            oldhost, oldpid = holder
            if oldhost == host:
                if oldpid != os.getpid() and _alive(oldpid):
                    os.close(fd)
                    raise FolderInUse(self._busy(line))
            else:
                os.close(fd)
                raise FolderInUse(
                    f"{LOCK_FILE}: this folder is in use by a run on another host according to "
                    f"the lock file ({line}), which cannot be checked from here; delete "
                    f"{LOCK_FILE} if that run has ended")
        if line.strip():
            self.note = (f"{LOCK_FILE}: taking over from an earlier run that did not remove its "
                         f"lock file ({line}; killed?)")
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        text = f"host={host} pid={os.getpid()} started={stamp} entry={self.entry}\n"
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, text.encode(), 0)
            os.fsync(fd)
        except OSError as exc:
            os.close(fd)
            raise FolderInUse(f"{LOCK_FILE}: cannot take the lock of this folder: cannot "
                              f"write: {exc.strerror}") from None
        self._fd = fd
        return self

    @staticmethod
    def _busy(line: str) -> str:
        return (f"{LOCK_FILE}: this folder is in use by another run "
                f"({line or 'its holder line is not written yet'}); wait for it to end, or run in "
                f"another folder")

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd >= 0

    def release(self) -> None:
        """Remove the lock file (only our own) while still locked, then drop the lock."""
        if self._fd < 0:
            return
        try:
            if os.path.samestat(os.fstat(self._fd), os.stat(self.path)):
                os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = -1

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
