# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""text_table: titles and cells padded and aligned per column, long cells kept whole."""

from dynarray_ros.core.text_table import text_table


def test_columns_are_padded_and_aligned():
    table = text_table([('a', 4, '<'), ('n', 3, '>')], [('x', '1'), ('yy', '22')])
    assert table.splitlines() == ['a      n', 'x      1', 'yy    22']


def test_long_cells_are_not_cut():
    table = text_table([('name', 3, '<'), ('v', 2, '>')], [('pulse device', '8')])
    assert table.splitlines()[1] == 'pulse device  8'
