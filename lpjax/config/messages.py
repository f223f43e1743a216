"""The layout of what lpjax prints to a terminal: plain text within :data:`WIDTH` columns (the sweep's
report, ``--help``, the figures' notes). No JAX: the command line's help uses it."""

from __future__ import annotations

import textwrap

#: Columns of every printed paragraph.
WIDTH = 100


def wrap(text: str, indent: str = "", hang: str | None = None) -> list[str]:
    """``text`` wrapped to :data:`WIDTH`, first line after ``indent``, the others after ``hang``."""
    return textwrap.wrap(text, WIDTH, initial_indent=indent, subsequent_indent=indent if hang is None else hang,
                         break_on_hyphens=False, break_long_words=False) or [indent.rstrip()]
