# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
r"""
``make_markers``: printable fiducial markers at an exact physical size, as PNG and PDF.

A plain command-line tool (no ROS needed)::

    make_markers --dictionary DICT_4X4_50 --ids 0-3,7 --size 0.12 --dpi 300 --page a4 --output-dir markers

writes ``markers/DICT_4X4_50_id<N>.png`` (one marker each, ``--dpi`` stored in the file) and
``markers/DICT_4X4_50.pdf`` (vector, A4 or Letter pages, as many markers per page as fit).  Each marker
is its black square of side ``--size`` metres (default: the array file's ``fiducials.size``) in a white
quiet zone, above a scale bar of stated length and a label with the dictionary name and id.  Print at
100 % ("actual size") and measure the bar to check the printer's scale.
"""

import argparse
from dataclasses import dataclass
from pathlib import Path
import sys

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch, Rectangle
from matplotlib.path import Path as DrawPath
from matplotlib.textpath import TextPath
import numpy as np

from dynarray_ros.core.array_config import ArrayConfigError, load_array_config
from dynarray_ros.simulation.camera_renderer import marker_cells, RendererError

MM_PER_INCH = 25.4
# White margin around the black square, in marker cells: the detector needs one cell of white to see the
# square's outer edge against a background of any colour (more would keep a 12 cm 4x4 marker off A4).
QUIET_ZONE_CELLS = 1.0
# Scale bar candidates, m: the longest one not longer than the marker is drawn (a long bar is measured
# with a smaller relative error); markers under 1 cm still get the 1 cm bar.
SCALE_BAR_LENGTHS = (0.10, 0.05, 0.02, 0.01)
SCALE_BAR_THICKNESS_MM = 1.5
# Label: readable on a mounted print; a tile is widened to its label when the marker is narrower.
LABEL_POINTS = 8.0
LABEL_LINE_MM = 4.0
# Digits of the longest id (the largest predefined dictionary, DICT_APRILTAG_36h10, has ids 0..2319).
ID_DIGITS = 4
# Vertical gaps, mm: quiet zone -> bar, bar -> label.
BAR_GAP_MM = 1.0
LABEL_GAP_MM = 1.5
# Printable page sizes, mm, and the margin most office printers can reach.
PAGE_SIZES_MM = {'a4': (210.0, 297.0), 'letter': (215.9, 279.4)}
PAGE_MARGIN_MM = 10.0
# Space between markers on a page, mm (room to cut between them).
TILE_GAP_MM = 5.0
POINTS_PER_MM = 72.0 / MM_PER_INCH


class MarkerError(ValueError):
    """Raised for an unknown dictionary, an id out of range, a bad size or a marker too large for a page."""


def parse_ids(text):
    """
    Parse an id list such as ``'0-3,7'`` into sorted unique ints (``[0, 1, 2, 3, 7]``).

    Raises
    ------
    MarkerError
        Empty list, negative id, reversed range or anything but digits, ``-`` and ``,``.

    """
    ids = set()
    for part in str(text).split(','):
        part = part.strip()
        lo, sep, hi = part.partition('-')
        if not lo.strip().isdigit() or (sep and not hi.strip().isdigit()):
            raise MarkerError(f'bad id list {text!r}: expected ids and ranges such as 0-3,7')
        first, last = int(lo), int(hi) if sep else int(lo)
        if last < first:
            raise MarkerError(f'bad id range {part!r}: the end is below the start')
        ids.update(range(first, last + 1))
    return sorted(ids)


def scale_bar_length(side_m):
    """Return the scale bar length, m, for a marker of side ``side_m`` m (see `SCALE_BAR_LENGTHS`)."""
    for length in SCALE_BAR_LENGTHS:
        if length <= side_m + 1e-12:
            return length
    return SCALE_BAR_LENGTHS[-1]


def _text_width_mm(text):
    """Width of ``text`` set in the label font at `LABEL_POINTS`, mm."""
    return TextPath((0.0, 0.0), text, size=LABEL_POINTS).get_extents().width / POINTS_PER_MM


@dataclass(frozen=True)
class MarkerTile:
    """
    Geometry of one printed marker: black square, quiet zone, scale bar and label, all in mm.

    The tile's origin is its bottom-left corner, y up.  Build it with :meth:`create`.

    Attributes
    ----------
    dictionary_name : str
        Dictionary as given (printed on the label).
    marker_id : int
        Marker id.
    cells : ndarray, shape (n, n), bool
        True = black, row 0 at the top of the print, border included.
    side_mm : float
        Side of the black square, mm.
    bar_mm : float
        Scale bar length, mm.
    width_mm, height_mm : float
        Tile size, mm.
    labels : tuple of str
        The label lines, top to bottom.

    """

    dictionary_name: str
    marker_id: int
    cells: np.ndarray
    side_mm: float
    bar_mm: float
    width_mm: float
    height_mm: float
    labels: tuple

    @classmethod
    def create(cls, dictionary_name, marker_id, side_m, bar_m=None):
        """Lay out marker ``marker_id`` of ``dictionary_name`` with a black square of ``side_m`` m."""
        if not side_m > 0:
            raise MarkerError(f'marker side must be positive, got {side_m!r} m')
        try:  # the renderer's lookup: the same cells the simulated camera sees and the detector decodes
            cells = ~marker_cells(dictionary_name, int(marker_id))
        except RendererError as exc:
            raise MarkerError(str(exc)) from None
        n_cells = cells.shape[0]
        side_mm = 1000.0 * float(side_m)
        bar_mm = 1000.0 * float(bar_m if bar_m is not None else scale_bar_length(side_m))
        labels = (f'{dictionary_name} id {int(marker_id)}',
                  f'square {side_mm:g} mm, bar {bar_mm:g} mm')
        # sized for the longest id, so all tiles of a sheet line up in columns
        widest = (f'{dictionary_name} id {"8" * ID_DIGITS}',) + labels[1:]
        quiet = QUIET_ZONE_CELLS * side_mm / n_cells
        width = max(side_mm + 2.0 * quiet, bar_mm + 2.0 * quiet,
                    max(_text_width_mm(t) for t in widest) + 2.0 * quiet)
        height = (side_mm + 2.0 * quiet + SCALE_BAR_THICKNESS_MM + BAR_GAP_MM + LABEL_GAP_MM
                  + LABEL_LINE_MM * len(labels) + quiet)
        return cls(str(dictionary_name), int(marker_id), cells, side_mm, bar_mm, width, height, labels)

    @property
    def quiet_mm(self):
        """Width of the white quiet zone around the black square, mm."""
        return QUIET_ZONE_CELLS * self.side_mm / self.cells.shape[0]

    def square_origin(self):
        """Bottom-left corner of the black square in the tile, mm."""
        return (0.5 * (self.width_mm - self.side_mm), self.height_mm - self.quiet_mm - self.side_mm)

    def bar_box(self):
        """Scale bar rectangle ``(x, y, length, thickness)`` in the tile, mm."""
        _, y_square = self.square_origin()
        y = y_square - self.quiet_mm - BAR_GAP_MM - SCALE_BAR_THICKNESS_MM
        return (0.5 * (self.width_mm - self.bar_mm), y, self.bar_mm, SCALE_BAR_THICKNESS_MM)

    def square_path(self, x0, y0):
        """Return the black cells as one compound path, tile at ``(x0, y0)`` mm (no seams between cells)."""
        n = self.cells.shape[0]
        cell = self.side_mm / n
        sx, sy = self.square_origin()
        verts, codes = [], []
        for row, col in zip(*np.nonzero(self.cells)):
            x = x0 + sx + col * cell
            y = y0 + sy + (n - 1 - row) * cell
            verts += [(x, y), (x + cell, y), (x + cell, y + cell), (x, y + cell), (x, y)]
            codes += [DrawPath.MOVETO, DrawPath.LINETO, DrawPath.LINETO, DrawPath.LINETO, DrawPath.CLOSEPOLY]
        return DrawPath(verts, codes)

    def draw(self, ax, x0=0.0, y0=0.0):
        """Draw the tile on ``ax`` (data units mm, y up) with its bottom-left corner at ``(x0, y0)``."""
        # snap=False: a raster keeps the exact edges (anti-aliased) instead of rounding them to pixels
        ax.add_patch(PathPatch(self.square_path(x0, y0), facecolor='black', edgecolor='none', lw=0,
                               snap=False))
        bx, by, blen, bthick = self.bar_box()
        ax.add_patch(Rectangle((x0 + bx, y0 + by), blen, bthick, facecolor='black', edgecolor='none', lw=0,
                               snap=False))
        y = y0 + by - LABEL_GAP_MM
        for line in self.labels:
            ax.text(x0 + 0.5 * self.width_mm, y, line, ha='center', va='top', fontsize=LABEL_POINTS,
                    color='black')
            y -= LABEL_LINE_MM


def _canvas(width_mm, height_mm):
    """Return a white figure of the given size with one axes whose data units are mm, origin bottom-left."""
    fig = Figure(figsize=(width_mm / MM_PER_INCH, height_mm / MM_PER_INCH), facecolor='white')
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, width_mm)
    ax.set_ylim(0.0, height_mm)
    ax.set_axis_off()
    return fig, ax


def write_png(tile, path, dpi):
    """
    Write ``tile`` to ``path`` as a PNG at ``dpi`` (stored in the file) at its exact physical size.

    The canvas is widened to whole pixels (white), so a mm is exactly ``dpi / 25.4`` pixels everywhere.
    """
    px_per_mm = float(dpi) / MM_PER_INCH
    width = np.ceil(tile.width_mm * px_per_mm) / px_per_mm
    height = np.ceil(tile.height_mm * px_per_mm) / px_per_mm
    fig, ax = _canvas(width, height)
    tile.draw(ax, 0.5 * (width - tile.width_mm), height - tile.height_mm)
    fig.savefig(path, dpi=float(dpi), facecolor='white')


def page_layout(tiles, page='a4'):
    """
    Place tiles on pages, row by row from the top-left inside `PAGE_MARGIN_MM`.

    Returns
    -------
    list of list of (MarkerTile, x_mm, y_mm)
        One list per page; ``(x, y)`` is the tile's bottom-left corner on the page, mm from the page's
        bottom-left.

    Raises
    ------
    MarkerError
        A tile larger than the printable area of the page (write the PNG and print it on larger paper).

    """
    page_w, page_h = PAGE_SIZES_MM[page]
    usable_w, usable_h = page_w - 2.0 * PAGE_MARGIN_MM, page_h - 2.0 * PAGE_MARGIN_MM
    pages, current = [], []
    x, top, row_h = PAGE_MARGIN_MM, page_h - PAGE_MARGIN_MM, 0.0
    for tile in tiles:
        if tile.width_mm > usable_w or tile.height_mm > usable_h:
            raise MarkerError(f'a {tile.side_mm:g} mm marker ({tile.width_mm:.0f} x {tile.height_mm:.0f} mm '
                              f'with its margins) does not fit on {page.upper()} paper; use the PNG')
        if x + tile.width_mm > page_w - PAGE_MARGIN_MM + 1e-9:  # next row
            x, top, row_h = PAGE_MARGIN_MM, top - row_h - TILE_GAP_MM, 0.0
        if top - tile.height_mm < PAGE_MARGIN_MM - 1e-9:  # next page
            pages.append(current)
            current, x, top, row_h = [], PAGE_MARGIN_MM, page_h - PAGE_MARGIN_MM, 0.0
        current.append((tile, x, top - tile.height_mm))
        x += tile.width_mm + TILE_GAP_MM
        row_h = max(row_h, tile.height_mm)
    if current:
        pages.append(current)
    return pages


def write_pdf(tiles, path, page='a4'):
    """Write ``tiles`` to ``path`` as a vector PDF of ``page`` pages (see :func:`page_layout`)."""
    page_w, page_h = PAGE_SIZES_MM[page]
    # TrueType (Type 42) fonts keep the labels as searchable text in the PDF
    with matplotlib.rc_context({'pdf.fonttype': 42}), PdfPages(path) as pdf:
        for placed in page_layout(tiles, page):
            fig, ax = _canvas(page_w, page_h)
            for tile, x, y in placed:
                tile.draw(ax, x, y)
            pdf.savefig(fig, facecolor='white')


def build_parser():
    """Build the argument parser (exposed for the documentation and the tests)."""
    parser = argparse.ArgumentParser(prog='make_markers', description=__doc__.strip().split('\n\n')[0])
    parser.add_argument('--ids', required=True, help='marker ids, e.g. 0-3,7')
    parser.add_argument('--dictionary', default=None,
                        help="dictionary name, e.g. DICT_4X4_50 (default: the array file's "
                             'fiducials.dictionary)')
    parser.add_argument('--size', type=float, default=None,
                        help="side of the black square, m (default: the array file's fiducials.size)")
    parser.add_argument('--array-file', default=None,
                        help='array description file (default: the shipped one)')
    parser.add_argument('--dpi', type=float, default=300.0, help='PNG resolution, dots per inch')
    parser.add_argument('--page', choices=sorted(PAGE_SIZES_MM), default='a4', help='PDF page size')
    parser.add_argument('--scale-bar', type=float, default=None,
                        help='scale bar length, m (default: the longest of 10, 5, 2, 1 cm not above '
                             'the side)')
    parser.add_argument('--formats', default='png,pdf', help='comma-separated: png, pdf or both')
    parser.add_argument('--output-dir', default='markers', help='folder for the files (created)')
    return parser


def make_markers(args):
    """Write the files ``args`` asks for; return their paths."""
    formats = {f.strip().lower() for f in args.formats.split(',') if f.strip()}
    if not formats or formats - {'png', 'pdf'}:
        raise MarkerError(f'--formats: expected png, pdf or png,pdf, got {args.formats!r}')
    if not args.dpi > 0:
        raise MarkerError(f'--dpi must be positive, got {args.dpi!r}')
    dictionary, size = args.dictionary, args.size
    if dictionary is None or size is None:
        try:
            fiducials = load_array_config(args.array_file).fiducials
        except ArrayConfigError as exc:
            raise MarkerError(str(exc)) from None
        dictionary = fiducials.dictionary if dictionary is None else dictionary
        size = fiducials.size if size is None else size
    tiles = [MarkerTile.create(dictionary, i, size, args.scale_bar) for i in parse_ids(args.ids)]
    if 'pdf' in formats:
        page_layout(tiles, args.page)  # refuse a marker too large for the page before writing anything
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if 'png' in formats:
        for tile in tiles:
            written.append(out / f'{dictionary}_id{tile.marker_id}.png')
            write_png(tile, written[-1], args.dpi)
    if 'pdf' in formats:
        written.append(out / f'{dictionary}.pdf')
        write_pdf(tiles, written[-1], args.page)
    return written


def main(argv=None):
    """Console entry point: print the written files, exit code 1 with the reason on failure."""
    args = build_parser().parse_args(argv)
    try:
        written = make_markers(args)
    except MarkerError as exc:
        print(f'make_markers: {exc}', file=sys.stderr)
        return 1
    for path in written:
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
