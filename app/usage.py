"""Command-line input errors: one line on stderr naming the option, exit code 2, never a traceback."""

from __future__ import annotations

import re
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


# The live stream: every 10th tick (100 Hz at 1 kHz) still draws smooth 10 s plots, and it is what a software-
# rendered viewer keeps up with. With every 2nd tick and 100MB of history, a viewer in headless Chromium
# (SwiftShader, 2 cores) that connected after 6 min of serving had not drawn a frame 4 min later; with every
# 10th it drew the plots within 31 s (48 s after 10 min). The proxy drops the oldest data beyond its limit, so
# its memory stays bounded however long the app serves.
DEFAULT_LIVE_EVERY = 10
DEFAULT_RERUN_MEMORY = "25MB"  # late viewers' history: ~2 minutes of the stream (~0.21 MB/s at 100 Hz as an .rrd file)
_MEMORY_LIMIT = re.compile(r"(\d+(\.\d*)?) ?(B|kB|KiB|MB|MiB|GB|GiB|TB|TiB|%)")


def check_memory_limit(text: str) -> str:
    """`text` if rerun accepts it as a positive `--server-memory-limit` (e.g. 100MB, 1GiB, 5%), else
    ValueError. Zero is refused: it disables the history, and a late viewer then gets no blueprint."""
    match = _MEMORY_LIMIT.fullmatch(text.strip())
    if match is None:
        raise ValueError(f"not a memory size (like 100MB, 1GiB or 5%): {text!r}")
    if float(match.group(1)) <= 0:
        raise ValueError("must be positive (0 would keep no history, and a late viewer would get no layout)")
    return text.strip()
