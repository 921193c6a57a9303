# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Saving and reloading the evidence grid across restarts of the fusion node (its ``persist_path``).

File format (version 2): an uncompressed numpy ``.npz`` archive holding only plain arrays, read with
``allow_pickle=False`` so nothing in a file is ever unpickled or executed:

- ``header``: a 0-d unicode array with a JSON object ``{"magic": "dynarray_ros evidence grid",
  "format_version": 2, "world_frame": the frame the grid's cells are in, "grid": {"min": [3], "max": [3],
  "resolution": m, "shape": [3]},
  "n_updates", "n_flat", "p_min", "p_max", "forgetting", "scaling", "dtype": "<f8",
  "sha256": hex digest of the little-endian float64 log-odds bytes, "saved_unix_s"}``;
- ``log_odds``: (n_cells,) float64 little-endian.

Writes are atomic: the archive goes to a temporary file in the same directory, is fsync'ed, then
``os.replace``d over the target (and the directory fsync'ed), so a crash leaves either the old or the new
file, never a torn one.  Loading checks the magic, the format version, the grid (it must equal the
configured one), the world frame (it must be the frame the node's poses are in), the size, the checksum and
that every value is finite.  A file that fails is never used:
it is renamed to ``<name>.corrupt-<UTC timestamp>`` (unreadable, bad checksum, non-finite values) or
``<name>.mismatched-<UTC timestamp>`` (a valid file for another grid, world frame or format version) so the
next save
does not destroy it, and the reason is returned.  The path only ever comes from the caller (a node
parameter), never from a message.
"""

from dataclasses import dataclass
import datetime
import hashlib
import json
import os
from pathlib import Path
import tempfile
import time
from typing import Optional
import zipfile

import numpy as np

from dynarray_ros.acoustics.evidence_grid import EvidenceGrid

MAGIC = 'dynarray_ros evidence grid'
FORMAT_VERSION = 2

LOADED = 'loaded'
ABSENT = 'absent'
MISMATCHED = 'mismatched'
CORRUPT = 'corrupt'
STATUSES = (LOADED, ABSENT, MISMATCHED, CORRUPT)

# beyond the log-odds, an archive holds a header of a few hundred bytes and zip bookkeeping
_SIZE_SLACK_BYTES = 1 << 16


class PersistError(OSError):
    """The evidence grid could not be written (the message names the path and the reason)."""


@dataclass
class LoadResult:
    """
    Outcome of ``load_evidence``.

    Attributes
    ----------
    status : str
        ``'loaded'``, ``'absent'`` (no file: a fresh start), ``'mismatched'`` (valid file for another grid,
        world frame or version; set aside) or ``'corrupt'`` (unreadable or failed a check; set aside).
    message : str
        One line for the log and diagnostics.
    path : Path
        The file that was looked at.
    set_aside : Path or None
        Where a refused file was moved to.
    n_updates : int
        Updates held by the loaded grid (0 unless loaded).
    header : dict
        The file's header when it could be read.

    """

    status: str
    message: str
    path: Path
    set_aside: Optional[Path] = None
    n_updates: int = 0
    header: Optional[dict] = None

    @property
    def loaded(self):
        """True when the evidence was restored."""
        return self.status == LOADED


def _log_odds_bytes(log_odds):
    return np.ascontiguousarray(log_odds, dtype='<f8').tobytes()


def _grid_header(grid):
    return {'min': [float(v) for v in grid.min], 'max': [float(v) for v in grid.max],
            'resolution': float(grid.resolution), 'shape': [int(n) for n in grid.shape]}


def save_evidence(path, evidence: EvidenceGrid, world_frame: str):
    """
    Write ``evidence`` (an ``EvidenceGrid`` in ``world_frame``) to ``path`` atomically; returns the ``Path``.

    The caller must keep ``evidence`` from changing during the call (it copies the log-odds first, so
    holding a lock for the copy is enough: ``save_evidence(path, snapshot, frame)`` with a copied grid also
    works).  Raises ``PersistError`` when the directory does not exist or the write fails; a failed write
    leaves any previous file untouched.
    """
    if not isinstance(evidence, EvidenceGrid):
        raise TypeError(f'evidence must be an EvidenceGrid, got {type(evidence).__name__}')
    path = Path(path)
    if path.is_dir():
        raise PersistError(f'persist path {path} is a directory, expected a file name')
    directory = path.parent
    if not directory.is_dir():
        raise PersistError(f'persist path {path}: directory {directory} does not exist')
    log_odds = np.array(evidence.log_odds, dtype='<f8')
    header = {
        'magic': MAGIC,
        'format_version': FORMAT_VERSION,
        'world_frame': str(world_frame),
        'grid': _grid_header(evidence.grid),
        'n_updates': int(evidence.n_updates),
        'n_flat': int(evidence.n_flat),
        'p_min': float(evidence.p_min),
        'p_max': float(evidence.p_max),
        'forgetting': float(evidence.forgetting),
        'scaling': str(evidence.scaling),
        'dtype': '<f8',
        'sha256': hashlib.sha256(_log_odds_bytes(log_odds)).hexdigest(),
        'saved_unix_s': time.time(),
    }
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=directory)
    try:
        with os.fdopen(fd, 'wb') as f:
            np.savez(f, header=np.array(json.dumps(header, sort_keys=True)), log_odds=log_odds)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise PersistError(f'could not write the evidence grid to {path}: {exc}') from None
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        # make the rename itself durable
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass  # some file systems do not fsync directories; the data file itself is synced
    return path


def _set_aside(path, kind):
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    target = path.with_name(f'{path.name}.{kind}-{stamp}')
    n = 1
    while target.exists():
        target = path.with_name(f'{path.name}.{kind}-{stamp}-{n}')
        n += 1
    try:
        os.replace(path, target)
    except OSError:
        return None
    return target


class _Refused(Exception):
    def __init__(self, status, reason, header=None):
        super().__init__(reason)
        self.status = status
        self.reason = reason
        self.header = header


def _read_checked(path, grid, world_frame):
    """Return (header, log_odds (n_cells,)) of a file that passes every check, else raise _Refused."""
    expected_bytes = grid.n_cells * 8
    size = path.stat().st_size
    if size > expected_bytes + _SIZE_SLACK_BYTES:
        # refused before reading: a file this size cannot be this grid's (and may be a decompression bomb)
        raise _Refused(MISMATCHED, f'file is {size} bytes, the configured grid {grid.shape} needs about '
                                   f'{expected_bytes} bytes')
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = set(archive.files)
            if 'header' not in names or 'log_odds' not in names:
                raise _Refused(CORRUPT, f'not an evidence grid file (arrays {sorted(names)})')
            header_array = archive['header']
            if header_array.dtype.kind != 'U' or header_array.shape != ():
                raise _Refused(CORRUPT, 'header is not a text record')
            header = json.loads(str(header_array))
            if not isinstance(header, dict) or header.get('magic') != MAGIC:
                raise _Refused(CORRUPT, 'wrong magic: not an evidence grid file')
            version = header.get('format_version')
            if version != FORMAT_VERSION:
                raise _Refused(MISMATCHED, f'format version {version!r} is not supported (this build reads '
                                           f'version {FORMAT_VERSION})', header)
            if header.get('world_frame') != world_frame:
                raise _Refused(MISMATCHED, f'saved in world frame {header.get("world_frame")!r}, the poses '
                                           f'are in {world_frame!r}', header)
            stored = header.get('grid', {})
            current = _grid_header(grid)
            for key in ('min', 'max', 'resolution', 'shape'):
                if stored.get(key) != current[key]:
                    raise _Refused(MISMATCHED, f'saved for grid {key} {stored.get(key)}, the configured grid '
                                               f'has {key} {current[key]}', header)
            log_odds = archive['log_odds']
    except _Refused:
        raise
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
            UnicodeDecodeError) as exc:
        # json.JSONDecodeError is a ValueError
        raise _Refused(CORRUPT, f'unreadable ({type(exc).__name__}: {exc})') from None
    if log_odds.dtype != np.dtype('<f8') or log_odds.shape != (grid.n_cells,):
        raise _Refused(CORRUPT, f'log_odds has dtype {log_odds.dtype} and shape {log_odds.shape}, expected '
                                f'<f8 ({grid.n_cells},)', header)
    digest = hashlib.sha256(_log_odds_bytes(log_odds)).hexdigest()
    if digest != header.get('sha256'):
        raise _Refused(CORRUPT, 'checksum mismatch (the log-odds were altered or truncated)', header)
    if not np.all(np.isfinite(log_odds)):
        raise _Refused(CORRUPT, f'{int(np.count_nonzero(~np.isfinite(log_odds)))} log-odds are NaN or Inf',
                       header)
    for key in ('n_updates', 'n_flat'):
        value = header.get(key, 0)
        if not isinstance(value, int) or value < 0:
            raise _Refused(CORRUPT, f'header {key} {value!r} is not a count', header)
    return header, log_odds


def load_evidence(path, evidence: EvidenceGrid, world_frame: str):
    """
    Restore ``evidence`` (an ``EvidenceGrid`` in ``world_frame``, modified in place) from ``path``.

    Returns a ``LoadResult``. Only a file that passes every check (magic, format version, world frame equal
    to ``world_frame``, grid equal to ``evidence.grid``, size, sha256 of the log-odds, all finite) is used:
    then the log-odds, ``n_updates`` and ``n_flat`` are copied in (the sensor-model parameters of
    ``evidence`` are kept; a difference is mentioned in the message).  Any other file is moved aside
    (``.corrupt-<ts>`` / ``.mismatched-<ts>``) and ``evidence`` is left untouched.  Never raises for file
    content.
    """
    if not isinstance(evidence, EvidenceGrid):
        raise TypeError(f'evidence must be an EvidenceGrid, got {type(evidence).__name__}')
    path = Path(path)
    if not path.exists():
        return LoadResult(ABSENT, f'no saved evidence grid at {path}: starting empty', path)
    if not path.is_file():
        return LoadResult(CORRUPT, f'saved evidence grid {path} is not a regular file: not used', path)
    try:
        header, log_odds = _read_checked(path, evidence.grid, world_frame)
    except _Refused as refused:
        aside = _set_aside(path, refused.status)
        where = f'; moved to {aside}' if aside else '; could not be moved aside'
        return LoadResult(refused.status, f'saved evidence grid {path} refused ({refused.status}): '
                                          f'{refused.reason}{where}', path, aside, header=refused.header)
    except OSError as exc:
        return LoadResult(CORRUPT, f'saved evidence grid {path} could not be read: {exc}', path)
    evidence.log_odds[:] = log_odds
    evidence.n_updates = int(header.get('n_updates', 0))
    evidence.n_flat = int(header.get('n_flat', 0))
    notes = []
    for key in ('p_min', 'p_max', 'forgetting', 'scaling'):
        if header.get(key) != getattr(evidence, key):
            notes.append(f'{key} {header.get(key)!r} -> {getattr(evidence, key)!r}')
    extra = f' (sensor model changed since it was saved: {", ".join(notes)})' if notes else ''
    saved = header.get('saved_unix_s')
    when = ''
    if isinstance(saved, (int, float)):
        when = ' saved ' + datetime.datetime.fromtimestamp(saved, datetime.timezone.utc).strftime(
            '%Y-%m-%d %H:%M:%S UTC')
    return LoadResult(LOADED, f'evidence grid restored from {path}{when}: {evidence.n_updates} updates'
                      f'{extra}', path, n_updates=evidence.n_updates, header=header)
