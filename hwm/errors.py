"""Errors that users see. Every message names the file, line, step or atom at fault."""

from __future__ import annotations

import errno


class HwmError(Exception):
    """Base class for errors caused by bad input (files, text, arguments), not by bugs."""


class DomainError(HwmError):
    """A PDDL domain or problem file is malformed or uses unsupported features."""


class CodecError(HwmError, ValueError):
    """Text that should be a canonical atom, state, action or plan is malformed."""


class TaskError(HwmError):
    """A task file is malformed or refers to unknown objects/predicates."""


class PlanError(HwmError):
    """A plan is invalid: an action's preconditions do not hold at some step."""


class PlanningFailed(HwmError):
    """The planner found no plan within its limits."""


class UsageError(HwmError):
    """A command-line value the command cannot use: a missing input, an unwritable output, a bad setting."""


def one_line(text: str) -> str:
    """``text`` on one line: a user's error is one line on stderr, whatever the message was built from. Bytes
    that were not UTF-8 on the command line (surrogate escapes) are written as ``\\udcff``, not refused."""
    return " ".join(str(text).encode("utf-8", "backslashreplace").decode("utf-8").split())


# errno values that mean "this path cannot be used", whatever the path: the user's input, not a bug.
_PATH_ERRNOS = {
    errno.ENOENT: "no such file or folder", errno.EACCES: "permission denied", errno.EPERM: "not permitted",
    errno.EISDIR: "is a folder, expected a file", errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EEXIST: "already exists", errno.EROFS: "read-only file system", errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded", errno.ENAMETOOLONG: "file name too long",
    errno.ELOOP: "too many symbolic links",
    errno.ENOTEMPTY: "folder not empty", errno.EFBIG: "file too large", errno.EXDEV: "cannot move across file systems",
    errno.ETXTBSY: "file busy", errno.EMFILE: "too many open files",
}


def user_message(err: BaseException) -> str | None:
    """The one line a user's error becomes (bad input, a path that cannot be used), or None for a bug."""
    if isinstance(err, HwmError):
        return one_line(str(err))
    if isinstance(err, OSError) and err.errno in _PATH_ERRNOS:
        what = _PATH_ERRNOS[err.errno]
        names = [str(n) for n in (err.filename, err.filename2) if n is not None]
        return one_line(f"{' -> '.join(names)}: {what}" if names else f"{what} ({err})")
    if isinstance(err, UnicodeDecodeError):
        return one_line(f"an input file is not UTF-8 text ({err.reason} at byte {err.start}); save it as UTF-8")
    return None
