# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Localization accuracy on random reverberant scenes (the paper's section IV.B).

Each scene (``dynarray_ros.evaluation.scenes.random_scene(seed)``, seeds ``first .. first + n - 1``): a
shoebox room with RT60 0.3-0.5 s, diffuse ambient noise, SNR 10 dB at the microphones, 2 robot microphones
0.3 m apart at 1.2 m height, 2 wireless microphones within 3 m of the robot, the robot recording 10
packets of 2048 samples at 11025 Hz at each of 4 locations. The source estimate is
``SourceLocalizer``'s best source on the evidence grid (6 x 6 x 3 m, 0.1 m cells). Printed per scene: 3D
(and 2D) error with the wireless microphones and with the robot microphones alone; then means, medians and
timings.

Further conditions (``--conditions``), on the same scenes:
  ``sigma1cm`` / ``sigma2cm``: wireless positions reported with 1 / 2 cm Gaussian error per axis;
  ``ego``: robot ego-noise at the robot microphones 2 dB above the ambient (the paper: 51 vs 49 dBA).
Conditions that render a physics the localizer does not assume (speed of sound, microphone offsets, gains,
cardioids, an extended or a second source, 0 dB SNR): ``bench/model_mismatch.py``.

Turning at the stops (``--stop-headings N``, ``--stop-turn RAD``): the robot records each stop's packets
at ``N`` headings ``RAD`` apart (``acoustics.stop_turns``; default 1 heading, the paper's protocol).

The robot's ego-noise notch (``--ego-notch SAMPLES``): ``likelihood.ego_notch`` of the localizer (default
the setting's default; 0: no notch; ``acoustics.ego_noise``); with ``--ego-audible SHARE`` > 0
(``likelihood.ego_audible``) only while the ego-noise is heard (default 0: in every robot-only packet).

Rooms (``--room``): ``ours`` (``simulation.room_acoustics``) or ``pra``, the same rooms rendered by the
independent image-source simulator pyroomacoustics (``bench/pra_rooms.py``; needs
``python -m pip install pyroomacoustics==0.10.1``).

Usage::

    python bench/accuracy.py                 # 20 scenes, all conditions (about 5 minutes on 2 cores)
    python bench/accuracy.py --scenes 10 --conditions base
    python bench/accuracy.py --scenes 60 --conditions base --room pra
    python bench/accuracy.py --scenes 30 --conditions base --room pra --floor-reflection 0.5
    python bench/accuracy.py --conditions base --stop-headings 2     # turning 90 degrees at each stop
    python bench/accuracy.py --conditions ego --ego-notch 0          # without the ego-noise notch
    python bench/accuracy.py --conditions base --ego-audible 0.65    # the notch only while a fan is heard
"""

import argparse
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings  # noqa: E402
from dynarray_ros.acoustics.stop_turns import StopTurns, StopTurnSettings  # noqa: E402
from dynarray_ros.evaluation import scenes  # noqa: E402

CONDITIONS = ('base', 'sigma1cm', 'sigma2cm', 'ego')
ROOMS = ('ours', 'pra')


def _floor(text):
    """``--floor-reflection``: a coefficient, or a pyroomacoustics material name."""
    try:
        return float(text)
    except ValueError:
        return text


def _recorder(room, floor_reflection=None):
    """``scene -> recordings`` for the room simulator ``room`` (one of ROOMS), floor R (None: the walls')."""
    if room == 'ours':
        return lambda scene: scenes.record_scene(scene, scenes.build_acoustic_scene(
            scene, room=scenes.scene_room(scene, floor_reflection)))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import pra_rooms
    return lambda scene: pra_rooms.record_pra_scene(scene, floor_reflection=floor_reflection)


def _summary(name, wireless, robot):
    w = np.array(wireless)
    r = np.array(robot)
    fmt = ('%-9s wireless: mean %.3f m  median %.3f m  max %.3f m | robot only: mean %.3f m  median %.3f m'
           '  | robot-only / wireless mean %.1f')
    return fmt % (name, w.mean(), np.median(w), w.max(), r.mean(), np.median(r), r.mean() / w.mean())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--scenes', type=int, default=20, help='number of scenes (default 20)')
    ap.add_argument('--first', type=int, default=0, help='first seed (default 0)')
    ap.add_argument('--conditions', default=','.join(CONDITIONS),
                    help='comma-separated subset of %s' % (', '.join(CONDITIONS),))
    ap.add_argument('--room', choices=ROOMS, default='ours', help='room simulator (default ours)')
    ap.add_argument('--floor-reflection', type=_floor, default=None,
                    help="the floor's pressure reflection coefficient (default: the walls'; 0.5: a carpet); "
                         "with --room pra also a pyroomacoustics material name, e.g. carpet_cotton")
    ap.add_argument('--stop-headings', type=int, default=1,
                    help='headings the robot records at at each stop (default 1: no turn)')
    ap.add_argument('--stop-turn', type=float, default=StopTurnSettings.turn,
                    help='turn between those headings, rad (default pi/2)')
    ap.add_argument('--ego-notch', type=float, default=LikelihoodSettings.ego_notch,
                    help='likelihood.ego_notch, samples (default %(default)s; 0: no ego-noise notch)')
    ap.add_argument('--ego-audible', type=float, default=LikelihoodSettings.ego_audible,
                    help='likelihood.ego_audible: notch only while the ego-noise is heard this much (default '
                         '%(default)s: in every robot-only packet)')
    args = ap.parse_args(argv)
    likelihood = LikelihoodSettings(ego_notch=args.ego_notch, ego_audible=args.ego_audible)
    turns = StopTurns(StopTurnSettings(headings=args.stop_headings, turn=args.stop_turn))
    print(machine_line())
    record = _recorder(args.room, args.floor_reflection)
    conditions = [c for c in args.conditions.split(',') if c]
    bad = set(conditions) - set(CONDITIONS)
    if bad:
        ap.error('unknown conditions %s' % sorted(bad))
    seeds = list(range(args.first, args.first + args.scenes))
    results = {c: ([], [], [], []) for c in conditions}   # wireless 3D, robot 3D, wireless 2D, robot 2D
    render_s, localize_s, packet_ms = [], [], []
    print('seed kind    RT60  cond      | wireless 3D  2D    | robot-only 3D  2D   | render s  localize s')
    for seed in seeds:
        for cond in conditions:
            if cond in ('sigma1cm', 'sigma2cm'):
                continue
            ego = 2.0 if cond == 'ego' else None
            scene = scenes.with_stop_turns(scenes.random_scene(seed, ego_to_ambient_db=ego), turns)
            t0 = time.perf_counter()
            rec = record(scene)
            t_render = time.perf_counter() - t0
            variants = [(cond, scene)]
            if cond == 'base':
                for c, sigma in (('sigma1cm', 0.01), ('sigma2cm', 0.02)):
                    if c in conditions:
                        s2 = scenes.with_stop_turns(scenes.random_scene(seed, wireless_sigma=sigma), turns)
                        variants.append((c, s2))
            for c, sc in variants:
                w = scenes.localize_scene(sc, rec, use_wireless=True, likelihood=likelihood)
                r = scenes.localize_scene(sc, rec, use_wireless=False, likelihood=likelihood)
                for lst, v in zip(results[c], (w.error, r.error, w.error_2d, r.error_2d)):
                    lst.append(v)
                localize_s.append(w.seconds + r.seconds)
                packet_ms.append(1000 * w.seconds / max(w.packets_used, 1))
                print('%4d %-7s %.2f  %-9s | %6.3f  %6.3f   | %6.3f  %6.3f     | %6.1f  %6.2f'
                      % (seed, sc.source_kind, sc.rt60_s, c, w.error, w.error_2d, r.error, r.error_2d,
                         t_render, w.seconds + r.seconds), flush=True)
            render_s.append(t_render)
    print()
    print('%d scenes (seeds %d..%d), %s rooms, floor R %s, %d heading(s) per stop %.3f rad apart, '
          'ego_notch %g samples (ego_audible %g), 3D errors of the best source:'
          % (len(seeds), seeds[0], seeds[-1], args.room, args.floor_reflection or "as the walls",
             args.stop_headings, args.stop_turn, args.ego_notch, args.ego_audible))
    for c in conditions:
        print(_summary(c, results[c][0], results[c][1]))
        print('%-9s 2D:       mean %.3f m  median %.3f m            | robot only 2D: mean %.3f m  '
              'median %.3f m' % ('', np.mean(results[c][2]), np.median(results[c][2]),
                                 np.mean(results[c][3]), np.median(results[c][3])))
    print('paper (section IV.B): wireless 0.25 m, robot only 0.53 m; target here: wireless mean <= 0.15 m')
    print('median render time per scene %.1f s, localization of 40 packets %.2f s (both arrays), '
          '%.1f ms per packet with the wireless microphones'
          % (np.median(render_s), np.median(localize_s), np.median(packet_ms)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
