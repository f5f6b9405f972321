"""The one check of a file's format marker and version, shared by every file the project
reads back (policy files, evolve checkpoints, sweep job files).

It lives here, below ``evolve``, because ``policies`` is the lowest package both the
policy files and ``evolve`` may import; its natural home is ``shepherd2d.fileio``.
"""

from __future__ import annotations


def format_problem(data: object, *, marker: str, version: int | None, what: str) -> str | None:
    """Why ``data`` (a loaded file) is not a ``what`` this version reads, or None if it is.

    A file is a dict whose ``format`` is ``marker`` and, unless ``version`` is None, whose
    ``format_version`` is ``version``.  The reason is a phrase to put after the file name.
    """
    if not isinstance(data, dict) or data.get("format") != marker:
        return f"not a {what} (no {marker!r} marker)"
    if version is not None and data.get("format_version") != version:
        return f"{what} format version {data.get('format_version')!r}, this version reads {version}"
    return None


__all__ = ["format_problem"]
