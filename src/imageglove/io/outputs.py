"""Writing results without losing anything: an output is never an input, and a failed
run never leaves a truncated result in place of a good one.

Two guards every command that writes a file uses:

- :func:`refuse_overwriting_inputs` runs before the first frame is read: no output may be
  one of the inputs (the same file through a symbolic or hard link, ``sub/../x``, or an
  image inside an input folder), nor two outputs the same file.
- :func:`atomic_output` gives a writer a path in a fresh hidden folder beside the target;
  only when the writer and its check have succeeded is the file renamed into place
  (``os.replace``, atomic on one file system). On any failure the folder is removed and an
  existing file of that name is left byte for byte as it was.

The pose stream a live run writes is the exception: it is streamed to its final path so
that a run killed at any moment leaves every frame up to the last (``streams.files``),
and it opens that path only once the first frame has been read and tracked.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from imageglove.errors import InputError

#: The hidden folder a result is written into before it is renamed into place.
PARTIAL_PREFIX = ".imageglove-partial-"


def _same(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file: through links when both exist (inode and
    device), by their resolved paths otherwise."""
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _input_files(path: Path) -> list[Path]:
    """An input and, for a folder, the files directly in it (what a folder source reads)."""
    if path.is_dir():
        try:
            return [path, *sorted(p for p in path.iterdir() if p.is_file())]
        except OSError:
            return [path]
    return [path]


def refuse_overwriting_inputs(
    outputs: Sequence[tuple[str, Path | None]], inputs: Iterable[Path | None]
) -> None:
    """Raise InputError when an output would overwrite an input or another output.

    Parameters
    ----------
    outputs : (the option that names it, e.g. ``"--out"``; the path or None) per output
    inputs : the files and folders the command reads (None entries are skipped)

    Raises
    ------
    InputError
        One line naming the option, the path and the input it would destroy.
    """
    ins = [p for p in inputs if p is not None]
    named = [(flag, Path(p)) for flag, p in outputs if p is not None]
    for flag, out in named:
        if out.is_dir():
            raise InputError(f"{flag} {out}: is a folder; give a file name")
        for src in ins:
            if _same(out, src):
                raise InputError(
                    f"{flag} {out} is the input {src}: writing it would destroy the input; "
                    "give another file name"
                )
            if src.is_dir() and any(_same(out, f) for f in _input_files(src)[1:]):
                raise InputError(
                    f"{flag} {out} is a file in the input folder {src}: writing it would "
                    "destroy an input; give another file name"
                )
    for i, (flag, out) in enumerate(named):
        for other_flag, other in named[i + 1 :]:
            if _same(out, other):
                raise InputError(
                    f"{flag} and {other_flag} name the same file {out}; give each its own"
                )


def check_folder(target: Path, what: str) -> None:
    """Raise InputError when ``target``'s folder does not exist or cannot be written
    (checked before any frame is read; the write itself may still fail later)."""
    parent = Path(os.path.realpath(target)).parent
    if not parent.is_dir():
        raise InputError(f"{target}: cannot write the {what}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{target}: cannot write the {what}: the folder {parent} is read-only")


def _describe(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return f"{exc.strerror}: the disk is full or the file too large"
    return exc.strerror or str(exc)


def _partial_folder(target: Path, what: str) -> Path:
    parent = target.parent
    try:
        return Path(tempfile.mkdtemp(prefix=PARTIAL_PREFIX, dir=parent))
    except FileNotFoundError:
        raise InputError(
            f"{target}: cannot write the {what}: the folder {parent} does not exist"
        ) from None
    except OSError as exc:
        raise InputError(f"{target}: cannot write the {what} ({_describe(exc)})") from None


@contextlib.contextmanager
def atomic_outputs(targets: Sequence[Path], *, what: str = "file") -> Iterator[list[Path]]:
    """Paths to write ``targets`` to; each renamed into place when the block succeeds.

    Each path has its target's file name (writers that choose the format by suffix, such
    as OpenCV's, see the real one) in a hidden folder beside the target. A symbolic link
    as a target is followed: the file it points to is replaced, the link stays.

    Raises
    ------
    InputError
        The folder does not exist or cannot be written, a written file is missing, or a
        rename fails; targets are left as they were (those already renamed excepted).
    """
    real = [Path(os.path.realpath(t)) for t in targets]
    folders: dict[Path, Path] = {}
    try:
        paths = []
        for t in real:
            if t.parent not in folders:
                folders[t.parent] = _partial_folder(t, what)
            paths.append(folders[t.parent] / t.name)
        try:
            yield paths
        except InputError as exc:
            # a writer's message names the file it was given: name the user's instead
            msg = str(exc)
            for tmp, shown in zip(paths, targets, strict=True):
                msg = msg.replace(str(tmp), str(shown))
            raise InputError(msg) from None
        for tmp, t, shown in zip(paths, real, targets, strict=True):
            if not tmp.is_file():
                raise InputError(f"{shown}: the {what} was not written")
            try:
                if t.is_file():
                    shutil.copymode(t, tmp)  # a replaced file keeps its permissions
                os.replace(tmp, t)
            except OSError as exc:
                raise InputError(
                    f"{shown}: cannot put the {what} in place ({_describe(exc)})"
                ) from None
    finally:
        for folder in folders.values():
            shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def atomic_output(target: Path, *, what: str = "file") -> Iterator[Path]:
    """:func:`atomic_outputs` for one file."""
    with atomic_outputs([Path(target)], what=what) as (path,):
        yield path


def replace_folder(new: Path, target: Path) -> None:
    """Put the folder ``new`` in place of ``target`` (an existing one is removed only once
    the new one is in place)."""
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=PARTIAL_PREFIX, dir=target.parent)) / "old"
        os.replace(target, old)
    try:
        os.replace(new, target)
    except OSError as exc:
        if old is not None:
            os.replace(old, target)
        raise InputError(f"{target}: cannot put the folder in place ({_describe(exc)})") from None
    if old is not None:
        shutil.rmtree(old.parent, ignore_errors=True)


def write_error(path: Path, what: str, exc: OSError, *, done: str = "") -> InputError:
    """The one-line error for a failed write or close (a full disk named as such)."""
    tail = f"; {done}" if done else ""
    return InputError(f"{path}: cannot write the {what} ({_describe(exc)}){tail}")


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (links included, or the same resolved path)."""
    return _same(Path(a), Path(b))
