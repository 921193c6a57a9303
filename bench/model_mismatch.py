# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Robustness to a mismatched model: scenes rendered with a physics the estimator does not assume.

Each condition changes only the rendering of ``bench/accuracy.py``'s base scenes
(``scenes.random_scene(seed)``); the localizer keeps its nominal model (c = 343 m/s, the microphones at
their nominal positions, omnidirectional and equally sensitive, one point source):

  ``nominal``     the base scenes;
  ``c+1.5%``, ``c-1.5%``   rendered with a speed of sound 1.5 % above / below 343 m/s;
  ``mic1cm``      every microphone 1 cm (in a random direction) from where the localizer puts it (the robot
                  microphones in the base frame, so the same offset at every stop);
  ``gain6dB``     each channel scaled by a gain uniform in [-6, +6] dB;
  ``cardioid``    cardioid microphones, each facing a random direction (the diffuse ambient stays omni);
  ``extent10cm``  the source 7 coherent points: the centre and +-5 cm along each axis (10 cm extent);
  ``snr0dB``      ambient noise at 0 dB SNR (the scene drawn with ``snr_db=0``);
  ``second``      a second source (another signal) 6 dB weaker, 1.5 m or more from the first; the table's
                  error is the best entry's against the first, each line also gives the error of the entry
                  nearest to each source (``first``, ``second``) and the number of entries.

Remedies, where the localizer is told what differs (no longer nominal):

  ``c+1.5%told``, ``c-1.5%told``  the speed of sound rendered, given to the localizer (a robot sets the
                  array file's ``speed_of_sound`` from the air temperature, ``core.geometry.speed_of_sound``);
  ``mic1cm-sigma``  ``mic1cm`` with the localizer claiming the 1 cm as every microphone's uncertainty (1-sigma
                  per axis), which lets the delay fit (``acoustics.delay_fit``) fit the offsets;
  ``c+1.5%est``, ``c-1.5%est``  rendered at the other speed, the localizer still at 343 m/s but searching
                  the speed (``air.estimate_speed``, ``acoustics.speed_search``).

Rooms (``--room``): ``ours`` (``simulation.room_acoustics``) or ``pra`` (pyroomacoustics,
``bench/pra_rooms.py``; the cardioids are its own ``directivities.Cardioid``).

Usage::

    python bench/model_mismatch.py --scenes 10                       # every condition, our rooms
    python bench/model_mismatch.py --scenes 10 --room pra --conditions nominal,cardioid
    python bench/model_mismatch.py --scenes 10 --peak-candidates 8        # with the peak candidates
    python bench/model_mismatch.py --scenes 10 --phat-beta 0.85           # PHAT-beta instead of PHAT
    python bench/model_mismatch.py --scenes 10 --search-height 0          # the search within its reach only
    python bench/model_mismatch.py --scenes 10 --no-delay-fit             # the delay fit off

Each line also gives the best entry's relative margin (its ``margin`` over its ``score``), and the summary
how many gross errors (> ``GROSS_ERROR_M``) and how many good estimates (< ``GOOD_ERROR_M``) of the one-source
conditions have one below ``UNCERTAIN_MARGIN``: how far the margin tells a user which estimates to doubt.
"""

import argparse
import dataclasses
import math
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.acoustics.air import AirSettings  # noqa: E402
from dynarray_ros.acoustics.source_refinement import RefinementSettings  # noqa: E402
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings  # noqa: E402
from dynarray_ros.evaluation import scenes  # noqa: E402
from dynarray_ros.simulation.acoustic_simulator import AcousticScene  # noqa: E402
from dynarray_ros.simulation.noise_signals import seed_from  # noqa: E402
from dynarray_ros.simulation.room_acoustics import ImpulseResponse  # noqa: E402
from dynarray_ros.simulation.source_signals import source_signal  # noqa: E402

CONDITIONS = ('nominal', 'c+1.5%', 'c-1.5%', 'mic1cm', 'gain6dB', 'cardioid', 'extent10cm', 'snr0dB',
              'second', 'c+1.5%told', 'c-1.5%told', 'mic1cm-sigma', 'c+1.5%est', 'c-1.5%est')
#: the conditions rendered at another speed of sound: name -> relative change
SPEED_CONDITIONS = {'c+1.5%': 1.0, 'c-1.5%': -1.0, 'c+1.5%told': 1.0, 'c-1.5%told': -1.0, 'c+1.5%est': 1.0,
                    'c-1.5%est': -1.0}
ROOMS = ('ours', 'pra')
#: relative speed-of-sound error of the 'c+-1.5%' rows
SPEED_ERROR = 0.015
#: microphone position error of 'mic1cm', m
MIC_OFFSET_M = 0.01
#: channel gains of 'gain6dB' are uniform in +-this, dB
GAIN_SPREAD_DB = 6.0
#: half the source's extent in 'extent10cm', m
EXTENT_HALF_M = 0.05
#: level of the second source re the first, dB (at 1 m), and its least distance from the first, m
SECOND_SOURCE_DB = -6.0
SECOND_SOURCE_MIN_DISTANCE_M = 1.5
#: a source counts as found when an entry lies this close, m (Table 1's "within 0.2 m")
FOUND_WITHIN_M = 0.2
#: a best entry whose margin is below this fraction of its score is one to doubt: chosen on seeds 0-29 of the
#: one-source conditions in our rooms, with the wireless microphones (below it: 11 of the 13 estimates off by
#: > 0.5 m, 38 of the 333 within 0.1 m), held out on seeds 30-59 (6 of 6; 52 of 357)
UNCERTAIN_MARGIN = 0.1
#: an estimate this far off is a gross error, m (a wrong point of the room, not an imprecise one)
GROSS_ERROR_M = 0.5
#: an estimate this close is a good one, m
GOOD_ERROR_M = 0.1
#: resamples of the paired bootstrap of a ratio to nominal (at this count its 5th and 95th percentiles move
#: by at most 2 % between bootstrap seeds 0-4, over the 60-scene rows)
BOOTSTRAP_RESAMPLES = 20000
#: the bootstrap's resamples are drawn from this seed: the same per-scene errors give the same interval
BOOTSTRAP_SEED = 0


def _unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def cardioid_orientation(seed):
    """``mic -> unit vector (3,)``: a random facing per microphone position (room frame, m), from ``seed``."""
    return lambda mic: _unit(np.random.default_rng(seed_from(seed, 'cardioid', np.round(mic, 6))))


class ExtendedSourceRoom:
    """A room whose point source is the coherent points ``offsets`` (k, 3) m around it (mean response)."""

    def __init__(self, room, offsets):
        self.room = room
        self.offsets = np.asarray(offsets, float).reshape(-1, 3)
        self.speed_of_sound = room.speed_of_sound
        self.contains = room.contains

    def impulse_response(self, source, mic, sample_rate):
        """Mean of the room's responses from every point of the source to ``mic``: ``ImpulseResponse``."""
        src = np.asarray(source, float)
        irs = [self.room.impulse_response(src + o, mic, sample_rate) for o in self.offsets]
        lead = max(ir.lead for ir in irs)
        length = max(len(ir.taps) - ir.lead for ir in irs) + lead
        taps = np.zeros(length)
        for ir in irs:
            taps[lead - ir.lead:lead - ir.lead + len(ir.taps)] += ir.taps
        return ImpulseResponse(taps / len(irs), lead, float(sample_rate))

    reference_impulse_response = impulse_response


def extent_offsets():
    """Return the source points: the centre and +-EXTENT_HALF_M along each axis, (7, 3) m."""
    return np.vstack([np.zeros(3), EXTENT_HALF_M * np.eye(3), -EXTENT_HALF_M * np.eye(3)])


def _offset_scene(scene, rng):
    """Return the scene with every microphone MIC_OFFSET_M from its nominal position (for rendering)."""
    robot = {name: tuple(np.asarray(p, float) + MIC_OFFSET_M * _unit(rng))
             for name, p in scene.robot_microphones.items()}
    wireless = scene.wireless_positions + MIC_OFFSET_M * np.array([_unit(rng) for _ in scene.wireless_names])
    return dataclasses.replace(scene, robot_microphones=robot, wireless_positions=wireless)


def localizer_settings(condition, peak_candidates=None, phat_beta=None, search_height=None, delay_fit=None):
    """
    Return ``scenes.localize_scene`` settings of ``condition``: the speed search for ``est`` rows.

    ``peak_candidates``: ``refinement.peak_candidates``; ``phat_beta``: ``likelihood.phat_beta``;
    ``search_height``: ``refinement.search_height``; ``delay_fit``: ``refinement.delay_fit`` (None: the
    setting's default).
    """
    out = {'air': AirSettings(estimate_speed=True)} if condition.endswith('est') else {}
    refinement = {}
    if peak_candidates is not None:
        refinement['peak_candidates'] = int(peak_candidates)
    if search_height is not None:
        refinement['search_height'] = float(search_height)
    if delay_fit is not None:
        refinement['delay_fit'] = bool(delay_fit)
    if refinement:
        out['refinement'] = RefinementSettings(**refinement)
    if phat_beta is not None:
        out['likelihood'] = LikelihoodSettings(phat_beta=float(phat_beta))
    return out


def relative_margin(entries):
    """``SourceCluster.relative_margin`` of the best of ``entries`` (best first; NaN: no entry)."""
    return entries[0].relative_margin if entries else math.nan


def ratio_interval(values, reference, level=0.9):
    """
    Paired-bootstrap interval (lo, hi) of ``mean(values) / mean(reference)``, both (n,) per scene.

    The same scenes are drawn for both means (``BOOTSTRAP_RESAMPLES`` resamples of the n scenes, from
    ``BOOTSTRAP_SEED``); ``level`` is the interval's central probability.
    """
    values, reference = np.asarray(values, float), np.asarray(reference, float)
    if values.ndim != 1 or values.shape != reference.shape or not len(values):
        raise ValueError(f'need the same scenes for both means, got shapes {values.shape} and '
                         f'{reference.shape}')
    n = len(values)
    idx = np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, (BOOTSTRAP_RESAMPLES, n))
    ratios = values[idx].mean(axis=1) / reference[idx].mean(axis=1)
    return tuple(float(q) for q in np.percentile(ratios, [50.0 * (1 - level), 50.0 * (1 + level)]))


def margin_flags(errors, margins):
    """
    How the relative margin sorts estimates: ``(gross flagged, gross, good flagged, good)`` counts.

    ``errors`` (n,) m and ``margins`` (n,) relative margins of one-source localizations; gross: error >
    ``GROSS_ERROR_M``, good: error < ``GOOD_ERROR_M``, flagged: margin below ``UNCERTAIN_MARGIN`` (NaN
    counts as flagged: nothing vouches for the estimate).
    """
    errors, margins = np.asarray(errors, float), np.asarray(margins, float)
    flagged = ~(margins >= UNCERTAIN_MARGIN)
    gross, good = errors > GROSS_ERROR_M, errors < GOOD_ERROR_M
    return int((gross & flagged).sum()), int(gross.sum()), int((good & flagged).sum()), int(good.sum())


def second_source_position(scene):
    """World position (3,) m of the ``second`` condition's second source in ``scene``."""
    return _second_position(scene, _condition_rng(scene, 'second'))


def _condition_rng(scene, condition):
    return np.random.default_rng([scene.seed, 0x313, CONDITIONS.index(condition)])


def _second_position(scene, rng):
    """Draw a second source position (3,) m from ``rng``, >= SECOND_SOURCE_MIN_DISTANCE_M from the first."""
    half = scene.room_dimensions[:2] / 2
    lo = np.maximum(scene.grid.min[:2] + 0.3, -half + 0.5)
    hi = np.minimum(scene.grid.max[:2] - 0.3, half - 0.5)
    for _ in range(scenes.PLACEMENT_TRIES):
        pos = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(0.5, 2.0)])
        if np.linalg.norm(pos - scene.source_position) >= SECOND_SOURCE_MIN_DISTANCE_M:
            break
    return pos


def _second_source(scene, acoustic, rng):
    """Return a second ``AcousticScene`` (source only, SECOND_SOURCE_DB re the first) and its position."""
    pos = _second_position(scene, rng)
    kind = 'speech' if scene.source_kind == 'radio' else 'radio'
    duration = scene.n_locations * scene.location_period_s + scenes.RECORDING_TAIL_S
    sig = source_signal(kind, duration, scene.sample_rate, rng)
    sig *= math.sqrt(acoustic.signal_power / np.mean(sig ** 2)) * 10 ** (SECOND_SOURCE_DB / 20)
    return AcousticScene(acoustic.room, scene.to_room(pos), scene.sample_rate, sig,
                         speed_of_sound=acoustic.speed_of_sound, seed=scene.seed + 1), pos


def _room(render, room_kind, condition):
    orient = cardioid_orientation(render.seed) if condition == 'cardioid' else None
    if room_kind == 'ours':
        room = scenes.scene_room(render)
        room.mic_orientation = orient
    else:
        import pra_rooms
        room = pra_rooms.scene_pra_room(render, mic_orientation=orient)
        src = render.to_room(render.source_position)
        mics = np.vstack([render.to_room(render.mic_positions(k)) for k in range(render.n_locations)])
        points = extent_offsets() if condition == 'extent10cm' else np.zeros((1, 3))
        for o in points:                     # one image-source run per source point for all microphones
            room.impulse_responses(src + o, mics, render.sample_rate)
    return ExtendedSourceRoom(room, extent_offsets()) if condition == 'extent10cm' else room


def record_mismatched(scene, condition, room_kind='ours'):
    """
    Render ``scene`` under ``condition`` (one of CONDITIONS) in ``room_kind`` rooms.

    Returns ``(recordings, localization scene)``: ``scenes.record_scene``-style recordings and the scene the
    localizer is to be given (nominal, but for the remedies of the module docstring).
    """
    if condition not in CONDITIONS:
        raise ValueError('unknown condition %r; expected one of %s' % (condition, CONDITIONS))
    rng = _condition_rng(scene, condition)
    nominal = scenes.random_scene(scene.seed, snr_db=0.0) if condition == 'snr0dB' else scene
    render = nominal
    if condition in SPEED_CONDITIONS:
        render = dataclasses.replace(nominal, speed_of_sound=nominal.speed_of_sound
                                     * (1 + SPEED_CONDITIONS[condition] * SPEED_ERROR))
    elif condition in ('mic1cm', 'mic1cm-sigma'):
        same = _condition_rng(scene, 'mic1cm')   # both rows alike
        render = _offset_scene(nominal, same)
    if condition.endswith('told'):
        nominal = render
    elif condition == 'mic1cm-sigma':
        nominal = dataclasses.replace(nominal, wireless_sigma=MIC_OFFSET_M, robot_sigma=MIC_OFFSET_M)
    acoustic = scenes.build_acoustic_scene(render, room=_room(render, room_kind, condition))
    recordings = scenes.record_scene(render, acoustic)
    if condition == 'gain6dB':
        gains = 10 ** (rng.uniform(-GAIN_SPREAD_DB, GAIN_SPREAD_DB, len(render.channel_names)) / 20)
        recordings = [(k, t, (p * gains[None, :, None].astype(np.float32))) for k, t, p in recordings]
    elif condition == 'second':
        second, _ = _second_source(render, acoustic, rng)
        n = render.packet_samples * render.packets_per_location
        out = []
        for k, stamps, packets in recordings:
            extra = second.render_components(render.to_room(render.mic_positions(k)),
                                             k * render.location_period_s, n, include=('source',))['source']
            extra = extra.reshape(extra.shape[0], render.packets_per_location, -1).transpose(1, 0, 2)
            out.append((k, stamps, (packets + extra).astype(np.float32)))
        recordings = out
    return recordings, nominal


def nearest_errors(result, points):
    """Distance (m) from each of ``points`` (k, 3) to the nearest entry of a localization's sources (k,)."""
    entries = np.array([c.centroid for c in result.clusters]).reshape(-1, 3)
    if not len(entries):
        return np.full(len(points), np.inf)
    return np.linalg.norm(np.asarray(points)[:, None, :] - entries[None, :, :], axis=2).min(axis=1)


def _run(scene, cond, room, **tuning):
    """
    Return one scene's results under ``cond``: ``[(error, near, further, margin), ...]``, wireless then not.

    ``error``: the best entry's, m; ``near``: for ``second``, the nearest entries' errors to the first and
    the second source (2,) m and the number of entries, else None; ``further``: the further sources
    explaining away listed (``acoustics.explaining_away``); ``margin``: the best entry's ``relative_margin``.
    """
    rec, nominal = record_mismatched(scene, cond, room)
    out = []
    for use_wireless in (True, False):
        res = scenes.localize_scene(nominal, rec, use_wireless=use_wireless, keep_localizer=True,
                                    **localizer_settings(cond, **tuning))
        report = res.localizer.last_explaining_away
        near = None
        if cond == 'second':
            points = np.array([scene.source_position, second_source_position(scene)])
            near = (nearest_errors(res, points), res.n_clusters)
        out.append((res.error, near, 0 if report is None else report.found, relative_margin(res.clusters)))
    return out


def _margin_summary(results, conditions):
    """Print how the relative margin sorts the one-source conditions' estimates (``margin_flags``)."""
    single = [c for c in conditions if c != 'second']
    for k, name in ((0, 'wireless'), (1, 'robot only')):
        errors = [x[k][0] for c in single for x in results[c]]
        margins = [x[k][3] for c in single for x in results[c]]
        gross_flagged, gross, good_flagged, good = margin_flags(errors, margins)
        print('  relative margin < %.2f, %s, one-source conditions: %d of %d gross errors (> %.1f m), %d of '
              '%d good estimates (< %.1f m)'
              % (UNCERTAIN_MARGIN, name, gross_flagged, gross, GROSS_ERROR_M, good_flagged, good,
                 GOOD_ERROR_M))


def _summary(results, conditions, seeds, room):
    print()
    print('%d scenes (seeds %d..%d), %s rooms; mean (median, max) 3D error of the best cluster, m; '
          'ratio to nominal [90 %% paired-bootstrap interval], wireless then robot only'
          % (len(seeds), seeds[0], seeds[-1], room))
    ref = results.get('nominal')
    for c in conditions:
        w, r = (np.array([x[k][0] for x in results[c]]) for k in (0, 1))
        ratio = ''
        for k, errors in ((0, w), (1, r)):
            if ref:
                nominal = np.array([x[k][0] for x in ref])
                lo, hi = ratio_interval(errors, nominal)
                ratio += '  x%.2f [%.2f, %.2f]' % (errors.mean() / nominal.mean(), lo, hi)
        further = ['%d in %d' % (sum(x[k][2] for x in results[c]), sum(x[k][2] > 0 for x in results[c]))
                   for k in (0, 1)]
        print('%-11s wireless %.3f (%.3f, %.3f) | robot only %.3f (%.3f, %.3f)%s | further sources: wireless '
              '%s scenes, robot only %s'
              % (c, w.mean(), np.median(w), w.max(), r.mean(), np.median(r), r.max(), ratio, *further))
        if c == 'second':
            for k, name in ((0, 'wireless'), (1, 'robot only')):
                near = np.array([x[k][1][0] for x in results[c]])
                print('  second, %s: nearest entry to the first source %.3f (%.3f, %.3f), to the second '
                      '%.3f (%.3f, %.3f), %.1f entries; an entry within %.1f m of the first in %d scenes, of '
                      'the second in %d' % (name, near[:, 0].mean(), np.median(near[:, 0]), near[:, 0].max(),
                                            near[:, 1].mean(), np.median(near[:, 1]), near[:, 1].max(),
                                            np.mean([x[k][1][1] for x in results[c]]), FOUND_WITHIN_M,
                                            (near[:, 0] <= FOUND_WITHIN_M).sum(),
                                            (near[:, 1] <= FOUND_WITHIN_M).sum()))
    _margin_summary(results, conditions)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--scenes', type=int, default=10, help='number of scenes (default 10)')
    ap.add_argument('--first', type=int, default=0, help='first seed (default 0)')
    ap.add_argument('--conditions', default=','.join(CONDITIONS),
                    help='comma-separated subset of ' + ', '.join(CONDITIONS).replace('%', '%%'))
    ap.add_argument('--room', choices=ROOMS, default='ours', help='room simulator (default ours)')
    ap.add_argument('--peak-candidates', type=int, default=None,
                    help="the localizer's refinement.peak_candidates (default: the setting's default)")
    ap.add_argument('--phat-beta', type=float, default=None,
                    help="the localizer's likelihood.phat_beta (default: the setting's default, 1: PHAT)")
    ap.add_argument('--search-height', type=float, default=None,
                    help="the localizer's refinement.search_height, m (default: the setting's default)")
    ap.add_argument('--no-delay-fit', action='store_true',
                    help="the localizer's refinement.delay_fit off (it runs where a microphone claims an "
                         "uncertainty: the mic1cm-sigma row)")
    args = ap.parse_args(argv)
    conditions = [c for c in args.conditions.split(',') if c]
    bad = set(conditions) - set(CONDITIONS)
    if bad:
        ap.error('unknown conditions %s' % sorted(bad))
    print(machine_line())
    tuning = {'peak_candidates': args.peak_candidates, 'phat_beta': args.phat_beta,
              'search_height': args.search_height, 'delay_fit': False if args.no_delay_fit else None}
    print('localizer: refinement.peak_candidates %s, likelihood.phat_beta %s, refinement.search_height %s, '
          'refinement.delay_fit %s (None: the default)' % (args.peak_candidates, args.phat_beta,
                                                           args.search_height, tuning['delay_fit']))
    seeds = list(range(args.first, args.first + args.scenes))
    results = {c: [] for c in conditions}
    print('seed cond        | wireless 3D | robot-only 3D | s     | further sources (wireless, robot only) | '
          'relative margin (wireless, robot only)')
    for seed in seeds:
        scene = scenes.random_scene(seed)
        for cond in conditions:
            t0 = time.perf_counter()
            (w, wn, wf, wm), (r, rn, rf, rm) = _run(scene, cond, args.room, **tuning)
            results[cond].append(((w, wn, wf, wm), (r, rn, rf, rm)))
            extra = '' if wn is None else (' | nearest first/second: wireless %.3f %.3f (%d entries), robot '
                                           'only %.3f %.3f (%d)' % (*wn[0], wn[1], *rn[0], rn[1]))
            print('%4d %-11s | %6.3f      | %6.3f        | %5.1f | further %d %d | margin %.3f %.3f%s'
                  % (seed, cond, w, r, time.perf_counter() - t0, wf, rf, wm, rm, extra), flush=True)
    _summary(results, conditions, seeds, args.room)
    return 0


if __name__ == '__main__':
    sys.exit(main())
