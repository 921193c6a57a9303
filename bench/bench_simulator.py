# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Per-packet cost of the simulated graph's work, the way the soak runs it (default scenario, its tour).

Plays the default scenario's tour packet by packet (2048 samples at 11025 Hz = 186 ms of audio) and
times, in this one process and on the same inputs:

- ``audio``: `SimulatedWorld.render_audio` (the acoustic simulator's fast path);
- ``audio (baseline)``: the same packet rendered by another revision's acoustic_simulator
  (``--baseline-rev``, default the commit before the fast path) with the same scene, room, signal and
  seeds; the largest difference between the two renderings is printed too;
- ``image``: `SimulatedWorld.render_image` at the scenario's camera rate (per image and per packet; an
  unchanged view re-uses its noise-free render), and ``image (full render)`` the same frames each
  rendered in full;
- ``mic_localizer core``: `MicLocalizer.process_image` on those images;
- ``fusion core``: `SourceLocalizer.process_packet` on the packets, with the true microphone positions.

Medians and 90th percentiles, split into packets while the robot moves and while it stands, are printed
with the per-packet budget at ``--rate-factor`` (186 ms / rate factor of wall time per packet).

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_simulator.py [--seconds 40] [--rate-factor 5]``
(one BLAS thread, as the nodes use by default, see `dynarray_ros.core.blas_threads`).
"""

import argparse
import importlib.util
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.core.array_config import default_array_file, load_array_config  # noqa: E402
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,  # noqa: E402
                                                         SimulatedWorld)

DEFAULT_BASELINE = '2d9e7f8'  # the last commit before the acoustic fast path


def load_baseline(rev):
    """Import ``dynarray_ros/acoustic_simulator.py`` of git revision ``rev`` as a separate module."""
    src = subprocess.run(['git', '-C', str(REPO), 'show', f'{rev}:dynarray_ros/acoustic_simulator.py'],
                         check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / 'baseline_acoustic_simulator.py'
    path.write_text(src)
    spec = importlib.util.spec_from_file_location('baseline_acoustic_simulator', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def baseline_scene(mod, world):
    """Rebuild the world's acoustic scene with the baseline module (same room, signal, levels, seeds)."""
    sc, s = world.scenario, world.scene
    room = mod.ShoeboxRoom(sc.room.dimensions, sc.room.rt60_s, max_images=sc.room.max_images,
                           speed_of_sound=s.speed_of_sound, seed=sc.seed)
    return mod.AcousticScene(room, s.source_position, s.sample_rate, s.source_signal,
                             ambient_noise_db=s.ambient_noise_db, ego_noise_db=s.ego_noise_db,
                             sensor_noise_db=s.sensor_noise_db, speed_of_sound=s.speed_of_sound,
                             n_diffuse_directions=len(s._dirs), seed=sc.seed)


def stats(values):
    v = np.asarray(values, float) * 1e3
    return (f'median {np.median(v):6.1f} ms, p90 {np.percentile(v, 90):6.1f} ms (n={len(v)})' if len(v)
            else 'n=0')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=40.0, help='simulated seconds of the tour to play')
    ap.add_argument('--rate-factor', type=float, default=5.0)
    ap.add_argument('--baseline-rev', default=DEFAULT_BASELINE,
                    help='git revision of the baseline acoustic_simulator ("" to skip it)')
    ap.add_argument('--no-vision', action='store_true', help='skip the mic_localizer core')
    ap.add_argument('--no-fusion', action='store_true', help='skip the fusion core')
    args = ap.parse_args(argv)
    print(machine_line())

    cfg = load_array_config(str(default_array_file()))
    sc = load_scenario(default_scenario_file(), cfg)
    world = SimulatedWorld(sc, cfg)
    fs, n = cfg.sample_rate, cfg.packet_samples
    T = n / fs
    img_dt = 1.0 / sc.camera.rate_hz
    old = baseline_scene(load_baseline(args.baseline_rev), world) if args.baseline_rev else None
    full = SimulatedWorld(sc, cfg, run_tour=False)  # renders every frame in full, at the same poses
    full.reuse_static_render = False
    mic_loc = fusion = None
    if not args.no_vision:
        from dynarray_ros.vision.mic_localization import MicLocalizer
        mic_loc = MicLocalizer(cfg)
        mic_loc.set_camera(world.camera)
    if not args.no_fusion:
        from dynarray_ros.acoustics.source_localization import SourceLocalizer
        from dynarray_ros.core.microphone import KnownMicrophone
        fusion = SourceLocalizer.from_config(cfg)

    times = {k: {'moving': [], 'standing': []} for k in ('audio', 'audio (baseline)', 'fusion core')}
    t_img, t_vis = [], []
    t_img_full = []
    max_diff, peak = 0.0, 0.0
    next_img = 0.5 * img_dt
    n_packets = int(args.seconds / T)
    for k in range(n_packets):
        # the simulator node's order: move to the packet's mid-point, render, then any image due
        world.advance((k + 0.5) * T - world.t)
        pose = world.base_transform()
        moving = abs(world.robot.linear) > 1e-6 or abs(world.robot.angular) > 1e-6
        state = 'moving' if moving else 'standing'
        t0 = time.perf_counter()
        frames = world.render_audio(k * T, n, pose)
        times['audio'][state].append(time.perf_counter() - t0)
        if old is not None:
            room_mics = sc.room.to_room(world.microphone_positions(pose))
            ego = sc.room.to_room(pose.apply(sc.noise.ego_position)) if sc.noise.ego_db is not None else None
            t0 = time.perf_counter()
            ref = old.render(room_mics, k * T, n, ego_noise_position=ego)
            times['audio (baseline)'][state].append(time.perf_counter() - t0)
            ref = (world.gain * ref).astype(np.float32)
            max_diff = max(max_diff, float(np.max(np.abs(ref - frames))))
            peak = max(peak, float(np.max(np.abs(ref))))
        if fusion is not None:
            known = {name: KnownMicrophone(name, i, p, 0.01) for i, (name, p) in
                     enumerate(zip(world.channel_names, world.microphone_positions(pose)))}
            t0 = time.perf_counter()
            fusion.process_packet(frames, world.channel_names, k * T, known)
            times['fusion core'][state].append(time.perf_counter() - t0)
        world.advance((k + 1) * T - world.t)
        while next_img <= (k + 1) * T:
            world.advance(max(0.0, next_img - world.t))
            pose_i = world.base_transform()
            t0 = time.perf_counter()
            res = world.render_image(pose_i)
            t_img.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            full.render_image(pose_i)
            t_img_full.append(time.perf_counter() - t0)
            if mic_loc is not None:
                t0 = time.perf_counter()
                mic_loc.process_image(res.gray, next_img, pose_i)
                t_vis.append(time.perf_counter() - t0)
            next_img += img_dt
    per_packet_images = img_dt and T / img_dt
    budget = T / args.rate_factor
    print(f'{n_packets} packets ({n_packets * T:.1f} s simulated), {len(t_img)} images; '
          f'budget at {args.rate_factor:g}x: {budget * 1e3:.1f} ms of wall time per packet for everything')
    for name, d in times.items():
        for state in ('moving', 'standing'):
            if d[state]:
                print(f'  {name:18s} {state:8s}: {stats(d[state])}')
    if old is not None and times['audio (baseline)']['moving']:
        ratio = (np.median(times['audio (baseline)']['moving']) / np.median(times['audio']['moving']))
        print(f'  audio speed-up while moving (median baseline / median fast): {ratio:.1f}x; largest '
              f'sample difference {max_diff:.2e} (peak {peak:.3f} of full scale)')
    print(f'  image              per image: {stats(t_img)}; {per_packet_images:.2f} images per packet')
    print(f'  image (full render) per image: {stats(t_img_full)} (every frame rendered in full)')
    if t_vis:
        print(f'  mic_localizer core per image: {stats(t_vis)}')
    med = {name: np.median(d['moving'] + d['standing'])
           for name, d in times.items() if d['moving'] + d['standing']}
    vis = np.median(t_vis) if t_vis else 0.0
    total = med.get('audio', 0.0) + per_packet_images * (np.median(t_img) + vis) + med.get('fusion core', 0.0)
    print(f'  per packet, medians: simulator audio {med.get("audio", 0) * 1e3:.1f} + images '
          f'{per_packet_images * np.median(t_img) * 1e3:.1f} + mic_localizer '
          f'{per_packet_images * vis * 1e3:.1f} + fusion '
          f'{med.get("fusion core", 0) * 1e3:.1f} = {total * 1e3:.1f} ms of CPU per {budget * 1e3:.1f} ms '
          f'of wall at {args.rate_factor:g}x ({total / budget:.2f} cores)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
