"""Small text helpers every layer uses: one-line messages and file-name parts."""

from __future__ import annotations

import re

MAX_ONE_LINE = 500  # characters of a one-line message (an `error` in the record)


def one_line(e: BaseException, limit: int = MAX_ONE_LINE) -> str:
    """An exception as one line: its type and message, whitespace folded, at most `limit` characters."""
    return fold(f"{type(e).__name__}: {e}", limit)


def fold(text: str, limit: int = MAX_ONE_LINE) -> str:
    """`text` on one line (whitespace runs folded to one space), cut to `limit` characters."""
    return " ".join(str(text).split())[:limit]


def slug(text: str) -> str:
    """`text` as a file-name or entity-path part: runs of characters other than letters, digits, `_`,
    `.` and `-` become `_`."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text)).strip("._") or "x"
