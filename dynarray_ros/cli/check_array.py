# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
``check_array FILE``: what the loader understands of an array file, or why it refuses it.

A plain command-line tool (no ROS needed)::

    check_array config/array.yaml

prints the microphones (name, channel, mount, and the base-frame position or the marker id, offset and
size), the microphone pairs the localiser forms (robot-robot pairs are measured on every packet, pairs
with a wireless microphone only while its marker is seen), the grid (shape, cells, resolution) and the
memory its localisation needs with every pair cached, the ``tuning`` sections present (each checked by
its settings class, as the nodes do at start-up) and the loader's warnings.  Exit status 0 for a usable
file; 2 when the loader, a tuning section or the memory check refuses it, with the message naming the key.
The keys are described in ``docs/array_file.md``.
"""

import argparse
import sys
import warnings

from dynarray_ros.acoustics.source_localization import SETTINGS_CLASSES
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings
from dynarray_ros.acoustics.stream_inclusion import microphone_pairs
from dynarray_ros.core.array_config import ArrayConfigError, ArrayConfigWarning, load_array_config
from dynarray_ros.core.spatial_grid import check_grid_memory, GridTooLargeError
from dynarray_ros.vision.fiducial_detection import DetectorSettings
from dynarray_ros.vision.marker_pose import MarkerPoseSettings
from dynarray_ros.vision.mic_tracking import TrackerSettings

#: the settings class that reads each section of ``tuning`` (the classes the two localiser nodes build)
TUNING_CLASSES = {**SETTINGS_CLASSES, 'detector': DetectorSettings, 'marker_pose': MarkerPoseSettings,
                  'tracker': TrackerSettings}
#: exit status of a file the loader refuses (the nodes exit with the same status on a bad start-up value)
EXIT_REFUSED = 2


def _vector(v):
    return '[' + ', '.join(f'{x:g}' for x in v) + ']'


def _size_text(n_bytes):
    for unit, scale in (('GB', 1e9), ('MB', 1e6), ('kB', 1e3)):
        if n_bytes >= scale:
            return f'{n_bytes / scale:.1f} {unit}'
    return f'{n_bytes} B'


def microphone_lines(config):
    """One line per microphone: name, channel, mount and where it is (position, or marker id/offset/size)."""
    width = max(len(m.name) for m in config.microphones)
    lines = []
    for m in config.microphones:
        head = f'  {m.name:<{width}}  channel {m.channel:<3d} {m.mount:<8s}'
        if m.mount == 'robot':
            line = f'{head}  position {_vector(m.position)} m (base frame)'
        else:
            own = '' if m.size is None else ' (own size)'
            line = (f'{head}  marker id {m.fiducial_id}, offset {_vector(m.offset)} m (marker frame), '
                    f'marker {config.marker_size(m):g} m{own}')
        if m.latency:
            line += f', latency {1e3 * m.latency:.3f} ms (removed before GCC-PHAT)'
        lines.append(line)
    return lines


def pair_counts(config, min_separation):
    """
    Count the microphone pairs the localiser forms from this array.

    Returns ``(robot_pairs, wireless_pairs, dropped)``: pairs of two robot microphones that are at least
    ``min_separation`` m apart (measured on every packet), pairs with at least one wireless microphone
    (measured while its marker is seen; their separation is known only then), and the robot-robot pairs
    left out as degenerate, as ``(name_a, name_b, distance_m)``.
    """
    robot = [m for m in config.microphones if m.mount == 'robot']
    n_all = len(config.microphones)
    n_robot = len(robot)
    pairs, dropped = microphone_pairs([m.name for m in robot], [m.position for m in robot], min_separation)
    wireless_pairs = n_all * (n_all - 1) // 2 - n_robot * (n_robot - 1) // 2
    return int(pairs.shape[0]), wireless_pairs, dropped


def tuning_lines(config):
    """Check each ``tuning`` section with its settings class; return one line per section."""
    if not config.tuning:
        return ['tuning: none (every stage uses its built-in defaults, see docs/settings.md)']
    lines = ['tuning:']
    for section, values in config.tuning.items():
        config.settings(TUNING_CLASSES[section])
        keys = ', '.join(f'{k}={v!r}' for k, v in values.items()) or '(empty)'
        lines.append(f'  {section}: {keys}')
    return lines


def report(config, budget_bytes=None):
    """
    Return the lines ``check_array`` prints for a loaded :class:`ArrayConfig`.

    ``budget_bytes`` is the memory budget of the grid check (None: half of MemAvailable, as the nodes).
    Raises ArrayConfigError for a bad tuning section and GridTooLargeError for a grid that does not fit.
    """
    lines = [f'array file: {config.source}',
             f'audio: {config.sample_rate:g} Hz, packets of {config.packet_samples} samples '
             f'({config.packet_duration * 1e3:.1f} ms), speed of sound {config.speed_of_sound:g} m/s',
             f'frames: world {config.world_frame}, base {config.base_frame}; camera {config.camera.frame} at '
             f'{_vector(config.camera.position)} m',
             f'fiducials: {config.fiducials.dictionary}, marker size {config.fiducials.size:g} m',
             f'microphones: {len(config.microphones)} on {config.n_channels} channels']
    lines += microphone_lines(config)
    tuning = tuning_lines(config)
    min_separation = config.settings(LikelihoodSettings).min_separation
    robot_pairs, wireless_pairs, dropped = pair_counts(config, min_separation)
    lines.append(f'pairs: {robot_pairs + wireless_pairs}: {robot_pairs} robot-robot (every packet), '
                 f'{wireless_pairs} with a wireless microphone (while its marker is seen)')
    lines += [f'  dropped: {a}-{b}, {d:.2g} m apart (< min_separation {min_separation:g} m)'
              for a, b, d in dropped]
    all_pairs = len(config.microphones) * (len(config.microphones) - 1) // 2
    need = check_grid_memory(config.grid, all_pairs, budget_bytes)
    nx, ny, nz = config.grid.shape
    lines.append(f'grid: {nx} x {ny} x {nz} = {config.grid.n_cells} cells of {config.grid.resolution:g} m, '
                 f'from {_vector(config.grid.min)} to {_vector(config.grid.max)} m ({config.world_frame})')
    lines.append(f'memory: {_size_text(need)} with all {all_pairs} pairs cached')
    lines += tuning
    lines += [f'warning: {w}' for w in config.warnings]
    return lines


def main(argv=None):
    """Entry point: print what the loader understood of FILE, or its error (exit status 2)."""
    parser = argparse.ArgumentParser(prog='check_array', description=__doc__.strip().splitlines()[0])
    parser.add_argument('file', help='array file (YAML), see docs/array_file.md')
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            # the warnings are printed from config.warnings, once, with the rest of the report
            warnings.simplefilter('ignore', ArrayConfigWarning)
            config = load_array_config(args.file)
        lines = report(config)
    except (ArrayConfigError, GridTooLargeError) as exc:
        print(f'check_array: {exc}', file=sys.stderr)
        return EXIT_REFUSED
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
