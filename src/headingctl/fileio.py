"""Reading inputs and writing outputs: one place for the checks and the OS errors.

Every file the package reads or writes goes through this module, so that

- an input that is not a regular file (a FIFO, a device, a folder) is refused
  before it is opened, instead of blocking for ever on a read;
- an output location is checked *before* the work that fills it starts: its folder
  exists and takes a file, the name is not a folder, and an existing file is replaced
  only when the caller allows it;
- an output is written under a temporary name in its own folder and renamed into
  place, so a file is either whole or absent, and a failed write removes its
  temporary file;
- every :class:`OSError` becomes a :class:`FileAccessError`, one line that names the
  path and the operating system's reason, which the command-line edge prints and
  exits 2 on.
"""

from __future__ import annotations

import contextlib
import os
import stat
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

from .errors import HeadingctlError

__all__ = [
    "FileAccessError",
    "check_output_dir",
    "check_output_file",
    "make_dir",
    "open_text_output",
    "os_errors",
    "read_text",
    "remove",
    "replacing",
    "write_bytes",
    "write_text",
]


class FileAccessError(HeadingctlError):
    """A file that cannot be read or written, or may not be replaced.

    Parameters
    ----------
    path : str
        The path as the user gave it (with the option that named it, if any:
        ``"--csv out/run.csv"``). Alone, without ``reason``: the whole message.
    reason : str, optional
        What is wrong, e.g. ``"cannot be written (Read-only file system)"``.
    where : str, optional
        A place inside the file, e.g. ``"line 3"``.
    """

    def __init__(self, path: str | Path, reason: str | None = None, *, where: str = "") -> None:
        self.path = str(path)
        self.reason = reason or ""
        self.where = where
        if reason is None:
            super().__init__(self.path)
        else:
            super().__init__(f"{path}: {where}: {reason}" if where else f"{path}: {reason}")


def _reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


@contextlib.contextmanager
def os_errors(path: str | Path, doing: str = "written") -> Iterator[None]:
    """Turn an :class:`OSError` inside the block into a :class:`FileAccessError`.

    The message names ``path`` and the operating system's reason:
    ``"out.csv: cannot be written (Read-only file system)"``.
    """
    try:
        yield
    except OSError as e:
        raise FileAccessError(path, f"cannot be {doing} ({_reason(e)})") from None


def _check_regular(p: Path, what: str) -> None:
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise FileAccessError(p, "no such file") from None
    except OSError as e:
        raise FileAccessError(p, f"cannot be read ({_reason(e)})") from None
    if stat.S_ISDIR(mode):
        raise FileAccessError(p, f"is a directory, not {what}")
    if not stat.S_ISREG(mode):
        kinds = {
            stat.S_ISFIFO: "a named pipe (FIFO)",
            stat.S_ISCHR: "a device",
            stat.S_ISBLK: "a device",
            stat.S_ISSOCK: "a socket",
        }
        kind = next((k for test, k in kinds.items() if test(mode)), "a special file")
        raise FileAccessError(p, f"is {kind}, not {what}")


def read_text(path: str | Path, *, what: str = "a file", bom: bool = False) -> str:
    """The UTF-8 text of a regular file.

    Parameters
    ----------
    path : path
    what : str
        What the file should be, for the message (``"a TOML file"``).
    bom : bool
        Accept (and drop) a UTF-8 byte-order mark, as spreadsheet programs write
        at the start of CSV files.

    Raises
    ------
    FileAccessError
        The path is missing, not a regular file, unreadable or not UTF-8 (``where``
        gives the line of the first bad byte).
    """
    p = Path(path)
    _check_regular(p, what)
    # O_NONBLOCK: should the path have become a FIFO since the check, opening it does
    # not wait for a writer; on a regular file the flag has no effect
    with os_errors(p, "read"):
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise FileAccessError(p, f"is not a regular file; give {what}")
            data = fh.read()
    try:
        return data.decode("utf-8-sig" if bom else "utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise FileAccessError(
            p, f"is not UTF-8 text ({what} must be UTF-8)", where=f"line {line}"
        ) from None


def _probe_folder(folder: Path, shown: str) -> None:
    """Create and remove a file in ``folder``: the only test a read-only mount can't fool."""
    probe = folder / f".headingctl-probe-{uuid.uuid4().hex[:8]}"
    try:
        probe.touch(exist_ok=False)
    except OSError as e:
        raise FileAccessError(shown, f"folder {folder} cannot be written ({_reason(e)})") from None
    with contextlib.suppress(OSError):
        probe.unlink()


def _lead(p: Path, option: str) -> str:
    return f"{option} {p}" if option else str(p)


def _check_replaceable(q: Path, lead: str) -> None:
    """``q`` is absent or a regular file: a folder or a pipe in its place is refused."""
    if q.is_dir():
        raise FileAccessError(lead, f"{q} is a folder where a file is to be written; move it away")
    if (q.exists() or q.is_symlink()) and not q.is_file():
        raise FileAccessError(lead, f"{q} exists and is not a regular file; not replaced")


def check_output_file(
    path: str | Path, *, overwrite: bool, option: str = "", suffixes: Sequence[str] = ()
) -> Path:
    """Refuse, before any work, an output file that cannot or may not be written.

    Parameters
    ----------
    path : path
    overwrite : bool
        Whether an existing file may be replaced.
    option : str
        The option that named the file (``"--csv"``), for the message.
    suffixes : sequence of str
        Allowed suffixes (lower case, with the dot); empty: any.

    Returns
    -------
    Path

    Raises
    ------
    FileAccessError
        An unsupported suffix, a missing or unwritable folder, a folder or a
        non-regular file at ``path``, or an existing file without ``overwrite``.
    """
    p = Path(path)
    lead = _lead(p, option)
    if suffixes and p.suffix.lower() not in suffixes:
        raise FileAccessError(
            lead, f"unsupported file type {p.suffix or '(none)'!r}; use " + ", ".join(suffixes)
        )
    folder = p.parent
    if not folder.is_dir():
        raise FileAccessError(lead, f"folder {folder} does not exist")
    if p.is_dir():
        raise FileAccessError(lead, "is a folder; give a file name")
    if p.exists() or p.is_symlink():
        if not overwrite:
            raise FileAccessError(
                lead, "exists; not overwritten (choose another name or pass --overwrite)"
            )
        if not p.is_file():
            raise FileAccessError(lead, "exists and is not a regular file; not replaced")
    _probe_folder(folder, lead)
    return p


def check_output_dir(
    path: str | Path,
    *,
    option: str = "",
    subfolders: Sequence[str] = (),
    files: Sequence[str] = (),
) -> Path:
    """Refuse, before any work, an output folder that cannot be made or written.

    The folder is created if missing (its parent must exist), after every other
    check has passed. The folder and each existing subfolder the writer will use
    are probed with a file of their own.

    Parameters
    ----------
    path : path
    option : str
        The option that named the folder (``"--out"``), for the message.
    subfolders : sequence of str
        Relative names of folders the writer will create: they must not exist as
        anything but folders.
    files : sequence of str
        Relative names (``"traces/a.csv"``) of files the writer will write: each
        must be absent or a regular file, and its folder must not be a file. Whether
        an existing one may be replaced is the caller's decision.

    Returns
    -------
    Path
    """
    p = Path(path)
    lead = _lead(p, option)
    if p.exists() and not p.is_dir():
        raise FileAccessError(lead, "exists and is not a folder")
    if not p.exists() and not p.parent.is_dir():
        raise FileAccessError(lead, f"folder {p.parent} does not exist")
    # every folder on the way to a file, outermost first ("traces" before "traces/a")
    subs = dict.fromkeys([*subfolders, *(str(d) for f in files for d in reversed(Path(f).parents))])
    subs.pop(".", None)
    for sub in subs:
        q = p / sub
        if q.exists() and not q.is_dir():
            raise FileAccessError(lead, f"{q} exists and is not a folder; move it away")
    for name in files:
        _check_replaceable(p / name, lead)
    if not p.exists():
        with os_errors(lead, "created"):
            p.mkdir()
    _probe_folder(p, lead)
    for sub in subs:
        if (p / sub).is_dir():
            _probe_folder(p / sub, lead)
    return p


def make_dir(path: str | Path) -> Path:
    """Create a folder (and missing parents) if absent; an OS error is one line."""
    p = Path(path)
    with os_errors(p, "created"):
        p.mkdir(parents=True, exist_ok=True)
    return p


def remove(path: str | Path) -> None:
    """Remove a file if present; an OS error is one line."""
    p = Path(path)
    with os_errors(p, "removed"):
        p.unlink(missing_ok=True)


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    The writer writes the temporary file (by name, so any library can); if it raises,
    the temporary file is removed and the target is untouched. An :class:`OSError`
    becomes a :class:`FileAccessError` naming ``path``.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with replacing(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text(), sorted(x.name for x in d.iterdir())
    ('hello', ['a.txt'])
    """
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp")
    try:
        with os_errors(p):
            yield tmp
            os.replace(tmp, p)  # atomic on POSIX: the file is whole or absent
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


@contextlib.contextmanager
def open_text_output(path: str | Path, *, newline: str | None = None) -> Iterator[IO[str]]:
    """A UTF-8 text stream that becomes ``path`` when the block ends without error.

    For outputs written piece by piece (a long CSV): the stream writes a temporary
    file beside ``path`` (see :func:`replacing`).
    """
    with replacing(path) as tmp, tmp.open("w", encoding="utf-8", newline=newline) as fh:
        yield fh


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`replacing`)."""
    p = Path(path)
    with replacing(p) as tmp:
        tmp.write_bytes(data)
    return p


def write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`replacing`)."""
    return write_bytes(path, text.encode("utf-8"))
