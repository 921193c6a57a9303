# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
make_markers: printed size checked by the package's own detector, scale bar, labels, page layout.

The PNGs are read as written (their dpi stored in the file); the PDF is rasterized by poppler's
``pdftocairo`` at a known dpi (anti-aliased; ``pdftoppm`` snaps rectangle edges to whole pixels: 1 px on
a 118 px bar) and its text layer read by ``pdftotext`` (Debian poppler-utils, installed by
scripts/setup.sh); those tests skip, saying so, where poppler is missing.
"""

from pathlib import Path
import shutil
import struct
import subprocess

import cv2
import numpy as np
import pytest

from dynarray_ros.cli.make_markers import (build_parser, main, make_markers, MarkerError, MarkerTile,
                                           PAGE_MARGIN_MM, PAGE_SIZES_MM, page_layout, parse_ids,
                                           scale_bar_length)
from dynarray_ros.vision.fiducial_detection import FiducialDetector

DICTIONARY = 'DICT_4X4_50'
IDS = [0, 1, 2, 3, 7]
SIZE_M = 0.04
PNG_DPI = 200.0
PDF_DPI = 150.0
# the tolerance on the printed side
SIZE_TOLERANCE = 0.005
METRES_PER_INCH = 0.0254
NO_POPPLER = ('poppler-utils (pdftocairo, pdftotext) not installed: run scripts/setup.sh to rasterize and '
              'read the PDF')
needs_poppler = pytest.mark.skipif(shutil.which('pdftocairo') is None or shutil.which('pdftotext') is None,
                                   reason=NO_POPPLER)


@pytest.fixture(scope='module')
def outputs(tmp_path_factory):
    """Write PNGs and the PDF once for the module; return the output folder."""
    out = tmp_path_factory.mktemp('markers')
    argv = ['--dictionary', DICTIONARY, '--ids', '0-3,7', '--size', str(SIZE_M), '--dpi', str(PNG_DPI),
            '--page', 'a4', '--output-dir', str(out)]
    written = make_markers(build_parser().parse_args(argv))
    assert sorted(p.name for p in written) == sorted(
        [f'{DICTIONARY}_id{i}.png' for i in IDS] + [f'{DICTIONARY}.pdf'])
    return out


@pytest.fixture(scope='module')
def pdf_pages(outputs):
    """Rasterize the PDF at PDF_DPI, grey; return the page images."""
    if shutil.which('pdftocairo') is None:
        pytest.skip(NO_POPPLER)
    prefix = outputs / 'page'
    pdf = outputs / f'{DICTIONARY}.pdf'
    subprocess.run(['pdftocairo', '-r', str(int(PDF_DPI)), '-gray', '-png', str(pdf), str(prefix)],
                   check=True, timeout=60)
    return [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in sorted(outputs.glob('page-*.png'))]


def _side_px(detection):
    """Mean side of the detected black square, px."""
    c = detection.corners
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


def _png_dpi(path):
    """Dots per inch from the PNG's pHYs chunk (pixels per metre)."""
    data = Path(path).read_bytes()
    at = data.index(b'pHYs')
    ppm_x, ppm_y, unit = struct.unpack('>IIB', data[at + 4:at + 13])
    assert unit == 1  # metres
    return ppm_x * METRES_PER_INCH, ppm_y * METRES_PER_INCH


def _bar_below(gray, detection, dpi):
    """
    Measure the scale bar under a detected marker: (length px, row of its middle, its x range).

    The darkness summed along the bar's middle row counts partly covered edge pixels by their coverage.
    """
    c = detection.corners
    x_lo, x_hi = c[:, 0].min(), c[:, 0].max()
    side = _side_px(detection)
    y0 = int(c[:, 1].max()) + 3  # inside the white quiet zone (one cell, much wider than 3 px)
    band = gray[y0:y0 + int(side)].astype(np.float64)
    x_mid = int(0.5 * (x_lo + x_hi))
    dark_rows = np.nonzero(band[:, x_mid] < 128)[0]
    assert dark_rows.size, 'no scale bar under the marker'
    first = dark_rows[0]
    run = first + np.argmax(band[first:, x_mid] >= 128)  # first light row after the bar
    row = int(0.5 * (first + run - 1))
    darkness = (255.0 - band[row]) / 255.0
    # the dark run through the marker's centre column (neighbouring tiles' bars lie beyond light gaps)
    light = darkness <= 0.5
    lo = x_mid - np.argmax(light[x_mid::-1]) - 1
    hi = x_mid + np.argmax(light[x_mid:]) + 2
    return float(darkness[lo:hi].sum()), y0 + row, (lo, hi)


def _check_sheet(gray, dpi, dictionary=DICTIONARY, size_m=SIZE_M):
    """Detect every marker at the stated size and its scale bar at the stated length; return the ids."""
    expected_side = dpi * size_m / METRES_PER_INCH
    expected_bar = dpi * scale_bar_length(size_m) / METRES_PER_INCH
    found = []
    for det in FiducialDetector(dictionary).detect(gray):
        assert abs(_side_px(det) / expected_side - 1.0) <= SIZE_TOLERANCE, (det.id, _side_px(det))
        bar, row, (lo, hi) = _bar_below(gray, det, dpi)
        assert abs(bar / expected_bar - 1.0) <= SIZE_TOLERANCE, (det.id, bar, expected_bar)
        # the label: ink under the bar, centred on the marker
        label = gray[row + 3:row + int(0.5 * expected_side), lo:hi]
        assert (label < 128).any(), 'no label under the scale bar of id %d' % det.id
        found.append(det.id)
    return sorted(found)


def test_png_markers_detected_at_the_stated_size(outputs):
    for marker_id in IDS:
        path = outputs / f'{DICTIONARY}_id{marker_id}.png'
        dpi_x, dpi_y = _png_dpi(path)
        assert dpi_x == pytest.approx(PNG_DPI, rel=1e-3) and dpi_y == pytest.approx(PNG_DPI, rel=1e-3)
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert _check_sheet(gray, PNG_DPI) == [marker_id]


def test_pdf_pages_detected_at_the_stated_size(pdf_pages):
    width_mm, height_mm = PAGE_SIZES_MM['a4']
    found = []
    for gray in pdf_pages:
        assert gray.shape == pytest.approx((height_mm / 25.4 * PDF_DPI, width_mm / 25.4 * PDF_DPI), abs=1.0)
        found += _check_sheet(gray, PDF_DPI)
    assert sorted(found) == IDS
    assert len(pdf_pages) == 1  # 4 cm markers: all five on one A4 page


@needs_poppler
def test_pdf_text_layer_names_dictionary_and_id(outputs):
    text = subprocess.run(['pdftotext', str(outputs / f'{DICTIONARY}.pdf'), '-'], check=True, timeout=60,
                          capture_output=True, text=True).stdout
    for marker_id in IDS:
        assert f'{DICTIONARY} id {marker_id}\n' in text
    assert 'square 40 mm, bar 20 mm' in text


@pytest.mark.parametrize('dictionary', ['DICT_APRILTAG_36h11', 'DICT_ARUCO_ORIGINAL', 'DICT_6X6_250'])
def test_other_dictionaries_detected_at_the_stated_size(tmp_path, dictionary):
    assert main(['--dictionary', dictionary, '--ids', '17', '--size', '0.03', '--dpi', '120',
                 '--formats', 'png', '--output-dir', str(tmp_path)]) == 0
    gray = cv2.imread(str(tmp_path / f'{dictionary}_id17.png'), cv2.IMREAD_GRAYSCALE)
    assert _check_sheet(gray, 120.0, dictionary, 0.03) == [17]


def test_parse_ids():
    assert parse_ids('0-3,7') == [0, 1, 2, 3, 7]
    assert parse_ids(' 5 , 2-2,1') == [1, 2, 5]
    for bad in ('', '3-1', '-2', 'a', '1,,2', '1-'):
        with pytest.raises(MarkerError):
            parse_ids(bad)


def test_scale_bar_is_the_longest_not_above_the_side():
    assert scale_bar_length(0.12) == 0.10
    assert scale_bar_length(0.05) == 0.05
    assert scale_bar_length(0.04) == 0.02
    assert scale_bar_length(0.005) == 0.01


def test_tile_geometry():
    tile = MarkerTile.create('dict_4x4_50', 3, 0.06)
    assert tile.cells.shape == (6, 6) and tile.cells[0].all() and tile.cells[:, -1].all()
    x, y = tile.square_origin()
    assert x >= tile.quiet_mm - 1e-9 and tile.height_mm - (y + tile.side_mm) == pytest.approx(tile.quiet_mm)
    bx, by, blen, _ = tile.bar_box()
    assert blen == pytest.approx(50.0) and y - by > tile.quiet_mm and 0.0 <= bx
    # the label line names the dictionary as given and the id
    assert tile.labels[0] == 'dict_4x4_50 id 3'
    # tiles of one dictionary and size have one width, so a sheet lines up in columns
    first, last = MarkerTile.create(DICTIONARY, 0, 0.03), MarkerTile.create(DICTIONARY, 49, 0.03)
    assert first.width_mm == last.width_mm


def test_page_layout_fills_pages_without_overlap():
    tiles = [MarkerTile.create('DICT_APRILTAG_36h11', i, 0.03) for i in range(40)]
    for page in ('a4', 'letter'):
        pages = page_layout(tiles, page)
        assert sum(len(p) for p in pages) == 40 and len(pages) > 1 and len(pages[0]) >= 9
        width, height = PAGE_SIZES_MM[page]
        for placed in pages:
            boxes = [(x, y, x + t.width_mm, y + t.height_mm) for t, x, y in placed]
            for x0, y0, x1, y1 in boxes:
                assert PAGE_MARGIN_MM - 1e-9 <= x0 and x1 <= width - PAGE_MARGIN_MM + 1e-9
                assert PAGE_MARGIN_MM - 1e-9 <= y0 and y1 <= height - PAGE_MARGIN_MM + 1e-9
            for i, a in enumerate(boxes):
                for b in boxes[i + 1:]:
                    assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]
    with pytest.raises(MarkerError, match='does not fit on A4'):
        page_layout([MarkerTile.create(DICTIONARY, 0, 0.2)], 'a4')


def test_errors_exit_non_zero_with_the_reason(tmp_path, capsys):
    common = ['--output-dir', str(tmp_path), '--size', '0.05']
    assert main(['--dictionary', 'DICT_NOPE', '--ids', '0'] + common) == 1
    assert 'unknown fiducial dictionary' in capsys.readouterr().err
    assert main(['--dictionary', DICTIONARY, '--ids', '50'] + common) == 1
    assert 'ids 0..49' in capsys.readouterr().err
    assert main(['--dictionary', DICTIONARY, '--ids', '0', '--formats', 'svg'] + common) == 1
    assert main(['--dictionary', DICTIONARY, '--ids', '0', '--size', '0.3',
                 '--output-dir', str(tmp_path)]) == 1
    assert 'use the PNG' in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written on failure


def test_size_and_dictionary_default_to_the_array_file(tmp_path):
    array = tmp_path / 'array.yaml'
    shipped = Path(__file__).resolve().parents[2] / 'config' / 'array.yaml'
    array.write_text(shipped.read_text().replace('size: 0.12 ', 'size: 0.035'))
    out = tmp_path / 'out'
    assert main(['--ids', '2', '--array-file', str(array), '--formats', 'png', '--dpi', '100',
                 '--output-dir', str(out)]) == 0
    gray = cv2.imread(str(out / 'DICT_4X4_50_id2.png'), cv2.IMREAD_GRAYSCALE)
    (det,) = FiducialDetector('DICT_4X4_50').detect(gray)
    assert _side_px(det) == pytest.approx(100.0 * 0.035 / METRES_PER_INCH, rel=SIZE_TOLERANCE)
