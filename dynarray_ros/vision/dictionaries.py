# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
OpenCV's predefined fiducial dictionaries: lookup by name, printed patterns, random match rate.

Every module that needs a dictionary (the detector, the renderer, the calibration boards) gets it from
:func:`get_dictionary`, so all of them accept the same names and see the same error-correction table.
"""

import math

import cv2
import numpy as np

# Correctable bits of the families whose OpenCV < 5 tables are wrong (4.8/4.10 ship 0 for the AprilTag
# families, i.e. no error correction at all, and 12 for ARUCO_MIP_36h12); these are OpenCV 5's values,
# floor((minimum Hamming distance - 1) / 2) of each family.
CORRECTION_BITS = {'DICT_APRILTAG_16h5': 2, 'DICT_APRILTAG_25h9': 4, 'DICT_APRILTAG_36h10': 4,
                   'DICT_APRILTAG_36h11': 5, 'DICT_ARUCO_MIP_36h12': 5, 'DICT_ARUCO_ORIGINAL': 1}


def dictionary_names():
    """Return the names of the predefined dictionaries this OpenCV build offers, e.g. ``'DICT_4X4_50'``."""
    return sorted(n for n in dir(cv2.aruco)
                  if n.startswith('DICT_') and isinstance(getattr(cv2.aruco, n), int))


def get_dictionary(name):
    """
    Return the OpenCV predefined dictionary called ``name`` (case-insensitive).

    The correctable bits of the AprilTag / ARUCO_MIP / ARUCO_ORIGINAL families are set to OpenCV 5's
    values on every OpenCV version (4.x has 0 for AprilTag 36h11, so a single misread bit loses the tag).

    Raises
    ------
    ValueError
        If ``name`` is not a predefined dictionary; the message lists the valid names.

    """
    names = dictionary_names()
    lookup = {n.upper(): n for n in names}
    key = str(name).strip().upper()
    if key not in lookup:
        raise ValueError('unknown fiducial dictionary %r; valid names: %s' % (name, ', '.join(names)))
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, lookup[key]))
    fixed = {k.upper(): v for k, v in CORRECTION_BITS.items()}.get(key)
    if fixed is not None and int(getattr(dictionary, 'maxCorrectionBits', fixed)) != fixed:
        try:
            dictionary.maxCorrectionBits = fixed
        except (AttributeError, TypeError):  # read-only binding: keep OpenCV's value
            pass
    return dictionary


def dictionary_size(dictionary):
    """Return the number of markers (ids ``0 .. n - 1``) of ``dictionary``."""
    return int(np.asarray(dictionary.bytesList).shape[0])


def marker_black_cells(dictionary, marker_id, n_cells):
    """
    Return the printed pattern of one marker: ``(n_cells, n_cells)`` bool, True = black, row 0 at the top.

    ``n_cells`` counts the black border (one cell each side); corner 0 of a detection is the top-left
    of this grid (the print's top-left, marker +y up and -x left).
    """
    if hasattr(cv2.aruco, 'generateImageMarker'):
        img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), int(n_cells), borderBits=1)
    else:  # OpenCV < 4.7
        img = cv2.aruco.drawMarker(dictionary, int(marker_id), int(n_cells), borderBits=1)
    return np.asarray(img) < 128


def random_match_rate(dictionary, error_correction_rate=0.6):
    """
    Return the probability that a random bit pattern decodes as some marker of ``dictionary``.

    Parameters
    ----------
    dictionary : cv2.aruco.Dictionary
        The dictionary.
    error_correction_rate : float
        Fraction of the dictionary's correctable bits the decoder accepts (OpenCV's rule).

    Returns
    -------
    float
        ``4 n_codes V(bits, t) / 2^bits`` with ``t = floor(maxCorrectionBits * rate)`` and ``V`` the
        Hamming-ball volume: 2.7e-4 for DICT_APRILTAG_36h11, 3.1e-3 for DICT_4X4_50, 6.1e-2 for
        DICT_4X4_1000.

    """
    bits = int(dictionary.markerSize) ** 2
    n_codes = dictionary_size(dictionary)
    t = int(int(getattr(dictionary, 'maxCorrectionBits', 0)) * float(error_correction_rate))
    volume = sum(math.comb(bits, i) for i in range(t + 1))
    return float(min(1.0, 4.0 * n_codes * volume / 2.0 ** bits))
