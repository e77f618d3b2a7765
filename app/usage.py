"""Command-line input errors: one line on stderr naming the option, exit code 2, never a traceback."""

from __future__ import annotations

from pathlib import Path


class UsageError(Exception):
    """Bad command-line input; the message names the option."""


def fail(option: str, message: str) -> UsageError:
    return UsageError(f"passivity-cbf: error: argument {option}: {message}")


def check_positive(*options: tuple[str, float]) -> None:
    """Each (option, value) must be > 0."""
    for option, value in options:
        if not value > 0:
            raise fail(option, f"must be positive, got {value}")


def check_writable(path: Path, option: str) -> None:
    """Fail early, naming `option`, if `path` cannot be written (tried for real: root ignores modes)."""
    existed = path.exists()
    try:
        if path.is_dir():
            raise IsADirectoryError(f"{path} is a directory")
        with open(path, "ab"):
            pass
    except OSError as err:
        raise fail(option, f"cannot write {path}: {err.strerror or err}") from None
    if not existed:
        path.unlink()
