# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
CPU per image of `MicLocalizer.process_image` on the default scenario's tour, with a reference check.

Renders ``--images`` camera images along the default scenario's tour (the soak's images: 640x480 mono8,
two wireless-microphone markers) and, with ``--bayer`` images, the same poses rendered as a raw
``bayer_rggb8`` mosaic and decoded as the mic_localizer node does (``image_encoding.decode_image``, the
grey demosaic plus the raw mosaic for the corner refinement).  Each sequence is fed ``--repeat`` times to
a fresh `MicLocalizer` (the tracker and the previous-pose prior see the tour in order); a pass's time per
image is measured with ``time.perf_counter`` and an image's time is its median over the passes.  Printed:
median and 90th percentile ms per image for each path.

Reference check: ``--save-reference PATH`` stores the images and every image's outputs (corners of every
detection, located microphone positions and covariances, world and camera frame) in an .npz;
``--reference PATH`` processes the stored images (so a renderer change cannot hide a detector change)
and prints the largest absolute differences against it, and whether the detection sets match.

Before / after in one run: ``--baseline-rev REV`` extracts ``dynarray_ros/`` of git revision REV and runs
this bench on it and on the working tree alternately (``--rounds`` times each, separate processes, the same
stored images), printing each round and the medians over the rounds with their ratio; the working tree's
outputs are checked against the reference every round.

OpenCV reference in the same run: every image is also given to OpenCV's ``ArucoDetector.detectMarkers``
with default ``DetectorParameters`` right after the localizer; its CPU median and the ratio
process_image / OpenCV are printed per sequence, with the machine line (CPU model, cores, load).

Sequences: ``mono`` (``--images`` images spread along the tour at the scenario's 3 Hz: new views),
``bayer`` (``--bayer`` of those poses as raw mosaics) and ``stream`` (``--stream`` consecutive frames at
``--stream-fps`` from ``--stream-start`` s: the end of a turn, then the robot dwells with both markers in
view, the static-marker path of a 30 fps camera).

Through the installed node: ``--node SECONDS`` starts ``<--install>/dynarray_ros/lib/dynarray_ros/
mic_localizer`` (default parameters, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_DOMAIN_ID`` from the
environment) and publishes the stream's dwell frames (cycled, new stamps) at ``--stream-fps`` for SECONDS
with camera_info and odometry, then prints images offered, received, processed and skipped from its
/diagnostics and its CPU time per processed image (``/proc/<pid>/stat``).

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_mic_localizer.py [--images 24] [--bayer 8] [--repeat 3]
[--stream 60] [--profile] [--save-reference PATH | --reference PATH] [--baseline-rev REV [--rounds 3]]
[--node SECONDS]``
(one BLAS thread, as the nodes use by default, see `dynarray_ros.core.blas_threads`).
"""

import argparse
import cProfile
import importlib
import io
import json
import os
from pathlib import Path
import pstats
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
# ``--repo DIR`` imports dynarray_ros from another tree (the baseline of --baseline-rev); inputs stay REPO's
CODE = Path(sys.argv[sys.argv.index('--repo') + 1]) if '--repo' in sys.argv[:-1] else REPO
sys.path.insert(0, str(CODE))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402


def _module(*names):
    """Import the first of ``names`` that exists: a --baseline-rev tree may have the flat layout."""
    for name in names:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError:
            continue
    raise ModuleNotFoundError(f'none of {names} in {CODE}')


load_array_config = _module('dynarray_ros.core.array_config', 'dynarray_ros.array_config').load_array_config
_scenario = _module('dynarray_ros.simulation.simulation_scenario', 'dynarray_ros.simulation_scenario')
default_scenario_file, load_scenario = _scenario.default_scenario_file, _scenario.load_scenario
SimulatedWorld = _scenario.SimulatedWorld
decode_image = _module('dynarray_ros.vision.image_encoding', 'dynarray_ros.image_encoding').decode_image
MicLocalizer = _module('dynarray_ros.vision.mic_localization', 'dynarray_ros.mic_localization').MicLocalizer

BAYER_ENCODING = 'bayer_rggb8'
# --node: the stream's frames from this tour time, s (the robot dwells at its first stop, both markers in
# view: cycled frames join without a jump), and the first image stamp, s
NODE_DWELL_START_S = 5.7
NODE_T0 = 1000.0


def render_tour(n_images, n_bayer):
    """Render the tour: config, camera, [(gray, stamp, pose (4, 4))], [(gray, mosaic, stamp, pose)]."""
    cfg = load_array_config(str(REPO / 'config' / 'array.yaml'))
    sc = load_scenario(default_scenario_file(), cfg)
    world = SimulatedWorld(sc, cfg)
    img_dt = 1.0 / sc.camera.rate_hz
    # spread the images over the whole tour (drive and dwell): every ``stride``-th camera frame
    tour_s = 40.0  # bench_simulator's default: the drives and the dwells of the default tour
    stride = max(1, int(tour_s / img_dt / max(n_images, 1)))
    sc_bayer = load_scenario(default_scenario_file(), cfg)
    sc_bayer.camera.encoding = BAYER_ENCODING
    bayer_world = SimulatedWorld(sc_bayer, cfg, run_tour=False)
    mono, bayer = [], []
    t = 0.5 * img_dt
    k = 0
    while len(mono) < n_images:
        world.advance(t - world.t)
        if k % stride == 0:
            pose = world.base_transform()
            res = world.render_image(pose)
            mono.append((res.gray.copy(), t, pose.as_matrix()))
            if len(bayer) < n_bayer and len(mono) % max(1, n_images // max(n_bayer, 1)) == 0:
                rb = bayer_world.render_image(pose)
                h, w = rb.bayer.shape
                dec = decode_image(rb.bayer.tobytes(), w, h, w, BAYER_ENCODING)
                bayer.append((dec.gray.copy(), dec.mosaic.copy(), t, pose.as_matrix()))
        t += img_dt
        k += 1
    return cfg, world.camera, mono, bayer


def render_stream(n_images, fps, start_s):
    """Render ``n_images`` consecutive camera frames at ``fps`` Hz from tour time ``start_s`` s (mono8)."""
    cfg = load_array_config(str(REPO / 'config' / 'array.yaml'))
    world = SimulatedWorld(load_scenario(default_scenario_file(), cfg), cfg)
    frames = []
    for k in range(n_images):
        t = start_s + k / float(fps)
        world.advance(t - world.t)
        pose = world.base_transform()
        frames.append((world.render_image(pose).gray.copy(), t, pose.as_matrix()))
    return frames


class OpenCVReference:
    """OpenCV's ``ArucoDetector.detectMarkers`` with default ``DetectorParameters``: the reference time."""

    def __init__(self, dictionary_name):
        import cv2
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name.upper()))
        self.detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())

    def __call__(self, gray):
        """Detect in one image; return (wall, CPU) seconds."""
        t0, c0 = time.perf_counter(), time.process_time()
        self.detector.detectMarkers(gray)
        return time.perf_counter() - t0, time.process_time() - c0


def _transform(M):
    Transform = _module('dynarray_ros.core.geometry', 'dynarray_ros.geometry').Transform
    return Transform(M[:3, :3], M[:3, 3])


def make_localizer(cfg, camera_gamma=None):
    """Build a MicLocalizer of the imported tree (``camera_gamma`` None: the detector default)."""
    if camera_gamma is None:
        return MicLocalizer(cfg)
    try:
        from dynarray_ros.vision.fiducial_detection import DetectorSettings
    except ImportError:  # a --baseline-rev tree from before the settings dataclasses
        return MicLocalizer(cfg, camera_gamma=camera_gamma)
    return MicLocalizer(cfg, detector=DetectorSettings(camera_gamma=camera_gamma))


def run_sequence(cfg, camera, frames, bayer, profiler=None, camera_gamma=None, reference=None):
    """
    Feed the frames to a fresh MicLocalizer: (per-image (wall, CPU) seconds (n, 2), outputs, reference).

    With ``reference`` (an OpenCVReference) each image is also given to it right after the localizer
    (the same load for both): its per-image (wall, CPU) seconds (n, 2), else None.
    """
    loc = make_localizer(cfg, camera_gamma)
    loc.set_camera(camera)
    times, outs, ref_times = [], [], []
    for fr in frames:
        if bayer:
            gray, mosaic, stamp, M = fr
            kw = dict(mosaic=mosaic, bayer_pattern=BAYER_ENCODING[len('bayer_'):-1])
        else:
            gray, stamp, M = fr
            kw = {}
        pose = _transform(M)
        if profiler is not None:
            profiler.enable()
        t0, c0 = time.perf_counter(), time.process_time()
        res = loc.process_image(gray, stamp, pose, **kw)
        times.append((time.perf_counter() - t0, time.process_time() - c0))
        if profiler is not None:
            profiler.disable()
        if reference is not None:
            ref_times.append(reference(gray))
        outs.append(res)
    return np.array(times), outs, (np.array(ref_times) if reference is not None else None)


def flatten(outs):
    """Per-image outputs as arrays: detection ids, corners, located names, positions, covariances."""
    det_ids, corners, loc_keys, pos, cov, pos_c, cov_c, status = [], [], [], [], [], [], [], []
    for i, r in enumerate(outs):
        for d in r.detections:
            det_ids.append((i, d.id))
            corners.append(d.corners)
        for m in r.located:
            loc_keys.append((i, m.marker_id))
            pos.append(m.position)
            cov.append(m.covariance)
            pos_c.append(m.position_camera)
            cov_c.append(m.covariance_camera)
            status.append('%d:%s:%s' % (i, m.name, m.status))
    return {'det_ids': np.array(det_ids, dtype=np.int64).reshape(-1, 2),
            'corners': np.array(corners, dtype=np.float64).reshape(-1, 4, 2),
            'loc_keys': np.array(loc_keys, dtype=np.int64).reshape(-1, 2),
            'position': np.array(pos, dtype=np.float64).reshape(-1, 3),
            'covariance': np.array(cov, dtype=np.float64).reshape(-1, 3, 3),
            'position_camera': np.array(pos_c, dtype=np.float64).reshape(-1, 3),
            'covariance_camera': np.array(cov_c, dtype=np.float64).reshape(-1, 3, 3),
            'status': np.array(status, dtype=str)}


def compare(name, now, ref):
    """Print the largest differences of one path's outputs against the reference; return True if within."""
    ok = True
    for key in ('det_ids', 'loc_keys', 'status'):
        same = now[key].shape == ref[key].shape and np.array_equal(now[key], ref[key])
        ok &= same
        print(f'  {name:6s} {key:18s}: {"identical" if same else "DIFFERENT"} '
              f'({len(now[key])} vs {len(ref[key])})')
    # absolute + relative (to each vector's / matrix's largest element); the pose covariance comes from a
    # central-difference Jacobian (1e-6 steps) whose round-off alone is ~1e-8 relative, so a last-bit
    # change of the corners moves the covariances by that much
    limits = {'corners': (1e-6, 0.0), 'position': (1e-9, 1e-9), 'position_camera': (1e-9, 1e-9),
              'covariance': (1e-9, 1e-9), 'covariance_camera': (1e-9, 1e-9)}
    for key, (atol, rtol) in limits.items():
        a, b = now[key], ref[key]
        if a.shape != b.shape:
            print(f'  {name:6s} {key:18s}: shape {a.shape} vs {b.shape}')
            ok = False
            continue
        diff = float(np.max(np.abs(a - b))) if a.size else 0.0
        # relative to each vector's / matrix's largest element (covariances are 1e-6..1e-3 m^2)
        scale = np.max(np.abs(b).reshape(len(b), -1), axis=1).reshape((-1,) + (1,) * (b.ndim - 1)) \
            if b.size else b
        rel = float(np.max(np.abs(a - b) / np.maximum(scale, 1e-300))) if a.size else 0.0
        within = bool(np.all(np.abs(a - b) <= atol + rtol * scale))
        ok &= within
        unit = 'px' if key == 'corners' else ('m^2' if 'cov' in key else 'm')
        print(f'  {name:6s} {key:18s}: max abs diff {diff:.3e} {unit}, max rel {rel:.3e} '
              f'({"ok" if within else "EXCEEDS"} {atol:g} {unit} + {rtol:g} relative)')
    return ok


def time_sequences(args, cfg, camera, sequences, prof):
    """Time each (name, frames, is_bayer) sequence and OpenCV's reference on it; print; (outputs, summary)."""
    reference = OpenCVReference(cfg.fiducials.dictionary)
    results, summary = {}, {}
    for name, frames, is_bayer in sequences:
        if not frames:
            continue
        passes, ref_passes = [], []
        outs = None
        for k in range(max(1, args.repeat)):
            t, o, rt = run_sequence(cfg, camera, frames, is_bayer, prof, args.camera_gamma, reference)
            passes.append(t)
            ref_passes.append(rt)
            outs = outs or o
        per_image = np.median(np.array(passes), axis=0)   # (n, 2): wall, CPU
        ref_image = np.median(np.array(ref_passes), axis=0)
        n_det = sum(len(r.detections) for r in outs)
        n_static = sum(getattr(d, 'static', False) for r in outs for d in r.detections)
        n_loc = sum(len(r.located) for r in outs)
        print(f'  {name:6s} process_image per image: wall {stats_ms(per_image[:, 0])} (n={len(frames)}, '
              f'{args.repeat} passes; {n_det} detections, {n_static} static, {n_loc} sightings)')
        print(f'  {name:6s} process_image per image: CPU  {stats_ms(per_image[:, 1])}; mean of each '
              f'image\'s fastest pass {np.mean(np.min(np.array(passes)[..., 1], axis=0)) * 1e3:6.2f} ms')
        ratio = float(np.median(per_image[:, 1]) / np.median(ref_image[:, 1]))
        print(f'  {name:6s} OpenCV detectMarkers (default parameters), same images: CPU '
              f'{stats_ms(ref_image[:, 1])}; process_image / OpenCV (CPU medians) {ratio:.2f}x')
        results[name] = flatten(outs)
        summary[name] = {'wall_median': float(np.median(per_image[:, 0])),
                         'wall_mean': float(np.mean(per_image[:, 0])),
                         'cpu_median': float(np.median(per_image[:, 1])),
                         'cpu_mean': float(np.mean(per_image[:, 1])),
                         # each image's fastest pass: the least disturbed by other load
                         'cpu_best_mean': float(np.mean(np.min(np.array(passes)[..., 1], axis=0))),
                         'opencv_cpu_median': float(np.median(ref_image[:, 1])),
                         'ratio_to_opencv': ratio}
    return results, summary


def stats_ms(t):
    v = np.asarray(t) * 1e3
    return f'median {np.median(v):6.2f} ms, p90 {np.percentile(v, 90):6.2f} ms, mean {np.mean(v):6.2f} ms'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--images', type=int, default=24, help='mono8 images along the tour')
    ap.add_argument('--bayer', type=int, default=8, help='of those poses, how many also as a Bayer mosaic')
    ap.add_argument('--repeat', type=int, default=3, help='passes over each sequence (per-image median)')
    ap.add_argument('--stream', type=int, default=60, help='consecutive mono8 frames timed as a stream '
                    '(0: none)')
    ap.add_argument('--stream-fps', type=float, default=30.0, help='frame rate of the stream, Hz')
    ap.add_argument('--stream-start', type=float, default=5.0, help='tour time of the stream\'s first '
                    'frame, s (5 s: the robot dwells at its first stop, both markers in view)')
    ap.add_argument('--profile', action='store_true', help='print a cProfile top-15 by tottime')
    ap.add_argument('--save-reference', metavar='PATH', help='store images and outputs here (.npz)')
    ap.add_argument('--reference', metavar='PATH', help='process the stored images, compare the outputs')
    ap.add_argument('--camera-gamma', type=float, default=None,
                    help='DetectorSettings.camera_gamma (default: the detector default, 1)')
    ap.add_argument('--cv-threads', type=int, default=None,
                    help='cv2.setNumThreads for the run (default: OpenCV\'s, one per core)')
    ap.add_argument('--baseline-rev', metavar='REV', help='also time git revision REV, alternating with this '
                    'tree (before / after in one run)')
    ap.add_argument('--rounds', type=int, default=3, help='alternating rounds of --baseline-rev')
    ap.add_argument('--node', type=float, default=0.0, metavar='SECONDS',
                    help='publish the stream to the installed mic_localizer for this long instead')
    ap.add_argument('--install', type=Path, default=REPO / 'install', help='colcon install base (--node)')
    ap.add_argument('--repo', metavar='DIR', help=argparse.SUPPRESS)
    ap.add_argument('--json', metavar='PATH', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    print(machine_line())
    if args.cv_threads is not None:
        import cv2
        cv2.setNumThreads(int(args.cv_threads))
    if args.baseline_rev:
        return before_after(args)
    if args.node:
        return through_node(args)

    cfg = load_array_config(str(REPO / 'config' / 'array.yaml'))
    if args.reference:
        ref = np.load(args.reference)
        mono = [(g, float(s), M) for g, s, M in zip(ref['mono_gray'], ref['mono_stamp'], ref['mono_pose'])]
        bayer = [(g, m, float(s), M) for g, m, s, M in
                 zip(ref['bayer_gray'], ref['bayer_mosaic'], ref['bayer_stamp'], ref['bayer_pose'])]
        _, camera, _, _ = render_tour(1, 0)
        print(f'{len(mono)} mono8 + {len(bayer)} {BAYER_ENCODING} images from {args.reference}')
    else:
        t0 = time.perf_counter()
        cfg, camera, mono, bayer = render_tour(args.images, args.bayer)
        print(f'rendered {len(mono)} mono8 + {len(bayer)} {BAYER_ENCODING} images of the default tour '
              f'in {time.perf_counter() - t0:.1f} s')
    stream = []
    if args.stream > 0:
        stream = render_stream(args.stream, args.stream_fps, args.stream_start)
        print(f'rendered {len(stream)} consecutive mono8 frames at {args.stream_fps:g} fps from '
              f'{args.stream_start:g} s of the tour (the robot dwells: the static-marker path)')
    prof = cProfile.Profile() if args.profile else None
    sequences = (('mono', mono, False), ('bayer', bayer, True), ('stream', stream, False))
    results, summary = time_sequences(args, cfg, camera, sequences, prof)
    print('  ' + machine_line() + ' (at the end)')
    if prof is not None:
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats('tottime').print_stats(15)
        print(s.getvalue())
    if args.save_reference:
        data = {'mono_gray': np.array([f[0] for f in mono]), 'mono_stamp': np.array([f[1] for f in mono]),
                'mono_pose': np.array([f[2] for f in mono]),
                'bayer_gray': np.array([f[0] for f in bayer]).reshape(-1, *mono[0][0].shape),
                'bayer_mosaic': np.array([f[1] for f in bayer]).reshape(-1, *mono[0][0].shape),
                'bayer_stamp': np.array([f[2] for f in bayer]),
                'bayer_pose': np.array([f[3] for f in bayer]).reshape(-1, 4, 4)}
        for name, flat in results.items():
            if name != 'stream':
                data.update({f'{name}_{k}': v for k, v in flat.items()})
        np.savez_compressed(args.save_reference, **data)
        print(f'reference saved to {args.save_reference}')
    ok = True
    if args.reference:
        for name, flat in results.items():
            if name == 'stream':
                continue  # rendered in every run, not stored
            ok &= compare(name, flat, {k: ref[f'{name}_{k}'] for k in flat})
        print('reference check: ' + ('all outputs within tolerance' if ok else 'OUTPUTS DIFFER'))
    if args.json:
        summary['within_reference'] = bool(ok)
        Path(args.json).write_text(json.dumps(summary))
    return 0 if ok else 1


def _cpu_s(pid):
    """User + system CPU seconds of process ``pid`` so far."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def through_node(args):
    """Publish the dwell frames at ``--stream-fps`` to the installed mic_localizer; print what it did."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image
    from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info
    from dynarray_ros.ros.codecs.diagnostics import diagnostic_values
    from dynarray_ros.ros.codecs.image import pixels_to_image
    from dynarray_ros.ros.codecs.odometry import transform_to_odometry
    cfg, camera, _, _ = render_tour(1, 0)
    fps = float(args.stream_fps)
    frames = render_stream(max(args.stream, 2), fps, NODE_DWELL_START_S)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    exe = args.install / 'dynarray_ros' / 'lib' / 'dynarray_ros' / 'mic_localizer'
    proc = subprocess.Popen([str(exe)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node('bench_mic_localizer_feed')
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub_img = node.create_publisher(Image, 'image_raw', reliable)
    pub_info = node.create_publisher(CameraInfo, 'camera_info', reliable)
    pub_odom = node.create_publisher(Odometry, 'odom', reliable)
    diags = {}

    def on_diag(msg):
        for st in msg.status:
            if 'mic_localizer' in st.name:
                diags.update(diagnostic_values(st))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    try:
        deadline = time.monotonic() + 60.0
        while not all(p.get_subscription_count() > 0 for p in (pub_img, pub_info, pub_odom)):
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline or proc.poll() is not None:
                print('mic_localizer did not connect')
                return 1
        n = int(round(args.node * fps))
        cpu0, t_start = _cpu_s(proc.pid), time.monotonic()
        frame = cfg.camera.frame
        for k in range(n):
            gray, _, M = frames[k % len(frames)]
            stamp = NODE_T0 + k / fps
            pose = _transform(M)
            for dt in (0.0, 0.5 / fps):   # odometry at and after the image: it covers the stamp
                pub_odom.publish(transform_to_odometry(pose, 0.0, 0.0, cfg.world_frame, cfg.base_frame,
                                                       stamp + dt))
            pub_info.publish(camera_to_camera_info(camera, stamp))
            pub_img.publish(pixels_to_image(gray, 'mono8', frame, stamp))
            while time.monotonic() < t_start + (k + 1) / fps:
                rclpy.spin_once(node, timeout_sec=max(0.0, t_start + (k + 1) / fps - time.monotonic()))
        wall = time.monotonic() - t_start
        drain = time.monotonic() + 3.0
        while time.monotonic() < drain:
            rclpy.spin_once(node, timeout_sec=0.1)
        cpu = _cpu_s(proc.pid) - cpu0
        done = int(float(diags.get('images', 0)))
        print(f'offered {n} images at {fps:g} fps for {wall:.1f} s to the installed mic_localizer '
              f'(default parameters)')
        for key in sorted(diags):
            # (the node's rates are over its last window, which ends in the drain: left out)
            if ('image' in key or 'process' in key or 'static' in key or 'queue' in key) \
                    and 'rate' not in key:
                print(f'  {key}: {diags[key]}')
        print(f'  processed {done} of {n} offered; node CPU {cpu:.1f} s = '
              f'{1e3 * cpu / max(done, 1):.1f} ms per processed image (all its threads, DDS included)')
        print('  ' + machine_line())
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(subprocess.signal.SIGINT)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()


def before_after(args):
    """Time ``--baseline-rev`` and this tree alternately in subprocesses; print rounds, medians, ratios."""
    tmp = Path(tempfile.mkdtemp(prefix='bench_mic_localizer_'))
    archive = subprocess.run(['git', '-C', str(REPO), 'archive', args.baseline_rev, 'dynarray_ros',
                              'config'],
                             check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(tmp)], input=archive, check=True)
    ref = args.reference
    if not ref:
        ref = str(tmp / 'reference.npz')
        cmd = [sys.executable, __file__, '--images', str(args.images), '--bayer', str(args.bayer),
               '--repeat', '1', '--save-reference', ref]
        if args.camera_gamma is not None:
            cmd += ['--camera-gamma', str(args.camera_gamma)]
        subprocess.run(cmd, check=True, capture_output=True)
        print(f'reference (this tree\'s outputs) saved to {ref}')
    rows = {'before': [], 'after': []}
    for k in range(max(1, args.rounds)):
        for label, code in (('before', tmp), ('after', REPO)):
            out = tmp / f'{label}_{k}.json'
            cmd = [sys.executable, __file__, '--repo', str(code), '--reference', ref, '--repeat',
                   str(args.repeat), '--json', str(out)]
            if args.camera_gamma is not None:
                cmd += ['--camera-gamma', str(args.camera_gamma)]
            if args.cv_threads is not None:
                cmd += ['--cv-threads', str(args.cv_threads)]
            run = subprocess.run(cmd, capture_output=True, text=True)
            if not out.exists():
                print(f'{label} run failed:\n{run.stdout}\n{run.stderr}')
                return 1
            res = json.loads(out.read_text())
            rows[label].append(res)
            load = os.getloadavg()[0]
            tree = args.baseline_rev if label == 'before' else 'working tree'
            print(f'round {k + 1} {label:6s} ({tree}):'
                  + ''.join(f' {p} wall median {res[p]["wall_median"] * 1e3:6.2f} ms, CPU median '
                            f'{res[p]["cpu_median"] * 1e3:6.2f}, mean {res[p]["cpu_mean"] * 1e3:6.2f} ms, '
                            f'{res[p].get("ratio_to_opencv", float("nan")):.2f}x OpenCV;'
                            for p in ('mono', 'bayer', 'stream') if p in res)
                  + f' within reference: {res["within_reference"]}; load {load:.2f}')
    print(f'medians over {args.rounds} rounds (each round: per-image medians of {args.repeat} passes; '
          f'cpu_best_mean: the mean over the images of each image\'s fastest pass):')
    for p in ('mono', 'bayer', 'stream'):
        if p not in rows['after'][0]:
            continue
        for stat in ('wall_median', 'cpu_median', 'cpu_mean', 'cpu_best_mean', 'ratio_to_opencv'):
            b = float(np.median([r[p][stat] for r in rows['before']]))
            a = float(np.median([r[p][stat] for r in rows['after']]))
            if stat == 'ratio_to_opencv':
                print(f'  {p:6s} process_image / OpenCV detectMarkers: before {b:.2f}x, after {a:.2f}x')
                continue
            print(f'  {p:6s} {stat:12s}: before {b * 1e3:6.2f} ms, after {a * 1e3:6.2f} ms, '
                  f'before / after {b / a:.2f}x')
    ok = all(r['within_reference'] for r in rows['after'])
    print('working tree outputs within the reference tolerance in every round: %s' % ok)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
