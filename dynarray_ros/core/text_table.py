# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""A plain-text table for terminal output: a header line and one line per row, columns padded to width."""

from typing import Sequence, Tuple

#: one column: title, width (characters) and alignment, '<' (left) or '>' (right)
Column = Tuple[str, int, str]


def text_table(columns: Sequence[Column], rows: Sequence[Sequence[str]]) -> str:
    """
    Return ``rows`` (already formatted cells, one per column) under the column titles, space-separated.

    A cell longer than its width is kept whole (the line grows) rather than cut.
    """
    def line(cells):
        return ' '.join(f'{cell:{align}{width}}' for cell, (_, width, align) in zip(cells, columns)).rstrip()
    return '\n'.join([line([title for title, _, _ in columns])] + [line(row) for row in rows])
