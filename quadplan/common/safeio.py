"""Every file quadplan writes or reads from a results directory or a scenario path goes through here.

The threat is a results directory (or a path) prepared by someone else: a symlink where a file will be
written (`DIR/.lock -> /etc/passwd`: as root, opening it for writing would truncate any file on the
machine), a FIFO or a device where a file will be read (`episodes.jsonl -> /dev/zero`, a FIFO as a
scenario: a read that never ends), or a file far larger than any the tool writes. So:

- a file is **written** to a temporary created exclusively (O_EXCL | O_NOFOLLOW) in the destination's
  own directory and renamed over the destination (`write_atomic`, `temporary_dir` for writers that open
  the path themselves, such as rerun): a rename replaces a symlink, it never follows one;
- a file that is **appended to or locked** in place is opened with O_NOFOLLOW and must be a regular file
  (`open_regular`);
- a file is **read** only when it is a regular file (after following symlinks: a link to a real file is
  the user's business), opened without blocking (a FIFO cannot stall the open), and never past a bound
  (`read_bounded`, `open_for_reading`).

Every refusal is an `UnsafeFile` (a ValueError) whose text is "<path>: <what>", for one-line errors.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
from pathlib import Path


class UnsafeFile(ValueError):
    """A path that is not a regular file where one is needed, or one that is too large; `str(e)` is
    "<path>: <what>"."""


def describe_mode(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symlink")):
        if test(mode):
            return name
    return "not a regular file"


def os_error_text(e: OSError) -> str:
    """An OSError as a short phrase ("No space left on device"), without the path Python adds."""
    return e.strerror or str(e)


def check_regular(fd: int, path) -> os.stat_result:
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        raise UnsafeFile(f"{path}: is {describe_mode(st.st_mode)}, not a regular file")
    return st


def open_for_reading(path, limit: int, what: str = "file"):
    """A binary file object for a regular file of at most `limit` bytes (symlinks followed); never blocks
    on a FIFO and never opens a device."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise UnsafeFile(f"{path}: cannot read the {what}: {os_error_text(e)}") from None
    try:
        st = check_regular(fd, path)
        if st.st_size > limit:
            raise UnsafeFile(f"{path}: the {what} is too large ({st.st_size} bytes; at most {limit})")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path, limit: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most `limit` bytes (it may not grow past it while read)."""
    with open_for_reading(path, limit, what) as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise UnsafeFile(f"{path}: the {what} is too large (more than {limit} bytes)")
    return data


def is_regular(path) -> bool:
    """The path exists and is a regular file, without following a final symlink."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def open_regular(path, flags: int, mode: int = 0o644) -> int:
    """os.open(path, flags | O_NOFOLLOW) that refuses a symlink or anything but a regular file (created
    with `mode` when O_CREAT is in `flags` and it does not exist)."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0) | os.O_NONBLOCK, mode)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise UnsafeFile(f"{path}: is a symlink; quadplan does not write through links") from None
        if e.errno == errno.ENXIO:  # a FIFO without a reader, opened for writing without blocking
            raise UnsafeFile(f"{path}: is a FIFO, not a regular file") from None
        raise
    try:
        check_regular(fd, path)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _exclusive_temp(directory: Path, name: str) -> tuple[int, Path]:
    for _ in range(100):
        tmp = directory / f".{name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0),
                         0o644)
        except FileExistsError:
            continue
        return fd, tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(directory))


def _check_destination(path: Path) -> None:
    """What a rename would replace must be a regular file, a symlink (replaced, not followed) or absent;
    a directory or a FIFO in its place is refused rather than clobbered."""
    with contextlib.suppress(FileNotFoundError):
        mode = os.lstat(path).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            raise UnsafeFile(f"{path}: is {describe_mode(mode)}, not a regular file")


def write_atomic(path, data: bytes) -> None:
    """Write `data` to `path` through an exclusive temporary in the same directory, fsync'ed, then
    renamed over it: readers see the old or the new file, never half; a symlink at `path` is replaced,
    never followed; on any failure the temporary is removed."""
    path = Path(path)
    _check_destination(path)
    fd, tmp = _exclusive_temp(path.parent, path.name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def replacing(path):
    """`with replacing(path) as tmp:` write `tmp` (a path in a fresh private directory beside `path`,
    for writers that open the path themselves); on success it is renamed over `path` (a symlink there is
    replaced, not followed), on failure removed."""
    path = Path(path)
    _check_destination(path)
    folder = Path(tempfile.mkdtemp(prefix=f".{path.name[:60]}.", dir=path.parent))
    try:
        tmp = folder / path.name
        yield tmp
        os.replace(tmp, path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def make_dir(path) -> Path:
    """mkdir -p `path`, which must then be a real directory (not a symlink to one elsewhere: files
    written into it would land outside the results directory)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    mode = os.lstat(path).st_mode
    if not stat.S_ISDIR(mode):
        raise UnsafeFile(f"{path}: is {describe_mode(mode)}, not a directory")
    return path


def check_writable_dir(folder, where: str) -> None:
    """Prove that files can be created in `folder` (exists, is a directory, accepts a new file): an
    exclusive probe file is created and removed. Raises UnsafeFile "<where>: <what>"."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UnsafeFile(f"{where}: directory {folder} does not exist")
    try:
        fd, tmp = _exclusive_temp(folder, "probe")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise UnsafeFile(f"{where}: cannot write in {folder}: {os_error_text(e)}") from None
