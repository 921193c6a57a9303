# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The one dictionary lookup of the package: names, error-correction table, printed patterns."""

import cv2
import numpy as np
import pytest

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.calibration.board import BoardSpec
from dynarray_ros.simulation.camera_renderer import marker_cells, RendererError
from dynarray_ros.vision.dictionaries import (CORRECTION_BITS, dictionary_names, dictionary_size,
                                              get_dictionary, marker_black_cells, random_match_rate)


def test_names_are_case_insensitive_and_unknown_ones_list_the_valid_names():
    assert {'DICT_4X4_50', 'DICT_APRILTAG_36h11', 'DICT_ARUCO_ORIGINAL'} <= set(dictionary_names())
    a, b = get_dictionary(' dict_apriltag_36H11 '), get_dictionary('DICT_APRILTAG_36h11')
    assert np.array_equal(np.asarray(a.bytesList), np.asarray(b.bytesList))
    with pytest.raises(ValueError, match='unknown fiducial dictionary .*DICT_4X4_50'):
        get_dictionary('DICT_5X5_42')
    # the renderer and the calibration boards use the same lookup, with their own error types
    with pytest.raises(RendererError, match='valid names: .*DICT_APRILTAG_36h11'):
        marker_cells('DICT_5X5_42', 0)
    with pytest.raises(CalibrationError, match='valid names'):
        BoardSpec('charuco', 5, 7, 0.04, 0.03, 'DICT_5X5_42').charuco_board()


def test_error_correction_table_and_random_match_rate():
    for name, bits in CORRECTION_BITS.items():
        if hasattr(cv2.aruco, name):
            assert int(get_dictionary(name).maxCorrectionBits) == bits, name
    d = get_dictionary('DICT_APRILTAG_36h11')
    assert dictionary_size(d) == 587
    # t = floor(5 * 0.6) = 3 correctable bits of 36: V = 1 + 36 + 630 + 7140
    assert random_match_rate(d) == pytest.approx(4 * 587 * 7807 / 2.0 ** 36)
    dense, sparse = get_dictionary('DICT_4X4_1000'), get_dictionary('DICT_4X4_50')
    assert random_match_rate(dense) > 10 * random_match_rate(sparse)
    assert random_match_rate(d, 0.0) == pytest.approx(4 * 587 / 2.0 ** 36)


def test_printed_pattern_has_a_black_border_and_matches_the_renderer():
    d = get_dictionary('DICT_4X4_50')
    black = marker_black_cells(d, 7, 6)
    assert black.shape == (6, 6) and black[0].all() and black[-1].all() and black[:, 0].all()
    assert not black[1:-1, 1:-1].all()
    np.testing.assert_array_equal(marker_cells('DICT_4X4_50', 7), ~black)
    with pytest.raises(RendererError, match='marker id 50 is not in DICT_4X4_50'):
        marker_cells('DICT_4X4_50', 50)
