# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
r"""
``calibrate_camera``: camera intrinsics from board images, then the paper's fiducial focal refinement.

A plain command-line tool (no ROS needed).  Two sub-commands::

    # 1. intrinsics + distortion from a folder of chessboard (or ChArUco) images -> ROS camera_info YAML
    calibrate_camera intrinsics --images calib/ --board chessboard --squares 9x7 --square-size 0.030 \\
        --model plumb_bob --output camera.yaml

    # 2. focal-length refinement from fiducials at known separations (paper section III.A)
    calibrate_camera refine-focal --camera camera.yaml --pairs pairs.yaml --marker-size 0.12 \\
        --dictionary DICT_4X4_50 [--fit-marker-size] --output camera_refined.yaml

``--squares`` counts squares (a 9x7-square chessboard has 8x6 inner corners).  ``intrinsics`` accepts
``--pairs`` too, running both steps in one go.  The pair file format is described in
:func:`dynarray_ros.calibration.focal_refinement.parse_pair_file`.  The RMS reprojection error and the
before/after inter-fiducial distance errors are printed; the exit code is non-zero on failure.
"""

import argparse
from pathlib import Path
import sys

import cv2
import numpy as np
import yaml

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.calibration.board import BoardSpec, detect_board
from dynarray_ros.calibration.focal_refinement import FiducialPairView, parse_pair_file, refine_focal_length
from dynarray_ros.calibration.intrinsics import calibrate_intrinsics, DISTORTION_MODELS
from dynarray_ros.vision.camera_model import CameraModel, CameraModelError
from dynarray_ros.vision.image_encoding import linearize_gray

IMAGE_SUFFIXES = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')


def _grid(text):
    try:
        a, b = text.lower().split('x')
        return int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected COLUMNSxROWS such as 9x7, got {text!r}')


def _image_files(folder):
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f'image folder {folder} does not exist')
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CalibrationError(f'no images ({", ".join(IMAGE_SUFFIXES)}) in {folder}')
    return files


def _read_gray(path):
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationError(f'cannot read image {path}')
    return img


def build_parser():
    """Build the argument parser (exposed for the documentation and the tests)."""
    parser = argparse.ArgumentParser(prog='calibrate_camera', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    intr = sub.add_parser('intrinsics', help='intrinsics + distortion from chessboard/ChArUco images')
    intr.add_argument('--images', required=True, help='folder of board images')
    intr.add_argument('--board', choices=('chessboard', 'charuco'), default='chessboard')
    intr.add_argument('--squares', type=_grid, required=True, help='squares across x down, e.g. 9x7')
    intr.add_argument('--square-size', type=float, required=True, help='square side, m')
    intr.add_argument('--marker-size', type=float, default=None, help='ChArUco marker side, m')
    intr.add_argument('--dictionary', default='DICT_4X4_50', help='ChArUco dictionary name')
    intr.add_argument('--legacy-pattern', action='store_true', help='ChArUco board from OpenCV < 4.6')
    intr.add_argument('--model', choices=DISTORTION_MODELS, default='plumb_bob', help='distortion model')
    intr.add_argument('--radial', type=int, default=None,
                      help='radial coefficients to estimate (default 2 plumb_bob, 6 rational, 4 equidistant)')
    intr.add_argument('--fix-principal-point', action='store_true')
    intr.add_argument('--fix-aspect-ratio', action='store_true')
    intr.add_argument('--zero-tangential', action='store_true')
    intr.add_argument('--camera-name', default='camera')
    intr.add_argument('--output', '-o', required=True, help='camera_info YAML to write')
    _add_refine_args(intr, required=False)

    ref = sub.add_parser('refine-focal', help='focal refinement from fiducials at known separations')
    ref.add_argument('--camera', required=True, help='camera_info YAML from the intrinsics step')
    ref.add_argument('--camera-name', default=None)
    ref.add_argument('--output', '-o', required=True, help='refined camera_info YAML to write')
    _add_refine_args(ref, required=True)
    return parser


def _add_refine_args(p, required):
    p.add_argument('--pairs', required=required, default=None,
                   help='YAML: images -> [[id_a, id_b, distance_m], ...] (see calibration.parse_pair_file)')
    p.add_argument('--pair-images', default=None, help='folder of the pair images (default: the YAML folder)')
    names = ['--fiducial-size'] + (['--marker-size'] if required else [])
    p.add_argument(*names, dest='fiducial_size', type=float, default=None,
                   help='fiducial side, m (default: the pair file, else 0.12)')
    p.add_argument('--fiducial-dictionary', default=None,
                   help='fiducial dictionary (default: the pair file, else DICT_4X4_50)')
    if required:
        p.add_argument('--dictionary', dest='fiducial_dictionary_alias', default=None,
                       help='same as --fiducial-dictionary')
    p.add_argument('--fit-marker-size', action='store_true',
                   help='also fit the effective marker size (needs sideways and depth separations)')
    p.add_argument('--fit-edge-offset', action='store_true',
                   help='also fit the detector edge offset, px (apply it to detected corners afterwards)')
    p.add_argument('--focal-prior-std', type=float, default=None,
                   help='relative 1-sigma of the input focal length (intrinsics: from the board fit)')
    p.add_argument('--gamma', type=float, default=1.0,
                   help='encoding gamma of the camera, undone before detection (2.2 for sRGB-like output; '
                        '1 = off); use the same value on the robot')
    p.add_argument('--refinement', default=None,
                   help='corner refinement: none/subpixel/contour/apriltag/edge (default: the detector\'s)')


def _detector(dictionary, refinement):
    from dynarray_ros.vision.fiducial_detection import DetectorSettings, FiducialDetector
    settings = DetectorSettings() if refinement is None else DetectorSettings(corner_refinement=refinement)
    return FiducialDetector(dictionary, settings)


def load_pair_views(pairs_path, images_dir, dictionary, refinement=None, out=sys.stdout, gamma=1.0):
    """
    Detect fiducials in the images of a pair file.

    Returns
    -------
    views : list of FiducialPairView
    options : dict
        The pair file's other keys.

    """
    path = Path(pairs_path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CalibrationError(f'cannot read fiducial pair file {path}: {exc}')
    pairs, options = parse_pair_file(data)
    folder = Path(images_dir) if images_dir else path.parent
    dictionary = dictionary or options.get('dictionary', 'DICT_4X4_50')
    detector = _detector(dictionary, refinement)
    views = []
    for name, plist in pairs.items():
        gray = linearize_gray(_read_gray(folder / name), gamma)
        dets = detector.detect(gray)
        corners = {int(d.id): np.asarray(d.corners, dtype=np.float64) for d in dets}
        wanted = {a for a, _, _ in plist} | {b for _, b, _ in plist}
        missing = sorted(wanted - set(corners))
        if missing:
            print(f'  {name}: markers {missing} not detected', file=out)
        views.append(FiducialPairView(corners, plist, name))
    return views, options


def _run_refine(args, camera, out, prior=None):
    dictionary = args.fiducial_dictionary or getattr(args, 'fiducial_dictionary_alias', None)
    views, options = load_pair_views(args.pairs, args.pair_images, dictionary, args.refinement, out,
                                     args.gamma)
    size = args.fiducial_size or float(options.get('marker_size', 0.12))
    prior = args.focal_prior_std if args.focal_prior_std is not None else prior
    result = refine_focal_length(views, camera, size, fit_marker_size=args.fit_marker_size,
                                 fit_edge_offset=args.fit_edge_offset, focal_prior_std=prior)
    print('fiducial focal-length refinement:', file=out)
    print(result.summary(), file=out)
    if args.fit_marker_size:
        print(f'set the fiducial size in the array file to {result.marker_size:.5f} m', file=out)
    if args.fit_edge_offset:
        print(f'detected corners must be moved outward by {result.edge_offset_px:+.4f} px: set the '
              f'mic_localizer parameter detector.edge_offset_px (or tuning.detector.edge_offset_px in the '
              f'array file) to {result.edge_offset_px:.4f}', file=out)
    return result


def _write_camera(camera, path, name, out):
    Path(path).write_text(camera.to_camera_info_yaml(name))
    print(f'wrote {path}', file=out)


def run(argv=None, out=sys.stdout):
    """Run the tool; returns the exit code (0 on success)."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'intrinsics':
            cols, rows = args.squares
            board = BoardSpec(args.board, cols, rows, args.square_size, args.marker_size, args.dictionary,
                              args.legacy_pattern)
            dets, size, n_files = [], None, 0
            for f in _image_files(args.images):
                gray = _read_gray(f)
                n_files += 1
                if size is None:
                    size = (gray.shape[1], gray.shape[0])
                elif size != (gray.shape[1], gray.shape[0]):
                    raise CalibrationError(f'{f.name} is {gray.shape[1]}x{gray.shape[0]}, the others '
                                           f'{size[0]}x{size[1]}')
                det = detect_board(gray, board, f.name)
                if det is None:
                    print(f'  {f.name}: board not found', file=out)
                else:
                    dets.append(det)
            print(f'board found in {len(dets)} of {n_files} images', file=out)
            calib = calibrate_intrinsics(dets, size, args.model, args.radial, args.fix_principal_point,
                                         args.fix_aspect_ratio, args.zero_tangential)
            cam = calib.camera
            for label, e in zip(calib.labels, calib.per_view_rms_px):
                print(f'  {label}: RMS {e:.3f} px', file=out)
            if calib.rejected:
                print(f'rejected as outliers: {", ".join(calib.rejected)}', file=out)
            std = calib.intrinsic_std
            pm = (lambda k: f' +- {std[k]:.3f}' if k in std else '')
            print(f'RMS reprojection error: {calib.rms_px:.4f} px over {len(calib.labels)} views', file=out)
            print(f'fx {cam.fx:.3f}{pm("fx")}  fy {cam.fy:.3f}{pm("fy")}  cx {cam.cx:.3f}{pm("cx")}  '
                  f'cy {cam.cy:.3f}{pm("cy")} px', file=out)
            print(f'{cam.distortion_model} D = {np.array2string(cam.D, precision=6)}', file=out)
            if args.pairs:
                prior = 2.0 * std['fx'] / cam.fx if 'fx' in std else None
                cam = _run_refine(args, cam, out, prior).camera
            _write_camera(cam, args.output, args.camera_name, out)
        else:
            text = Path(args.camera).read_text()
            camera = CameraModel.from_camera_info_yaml(text)
            name = args.camera_name or (yaml.safe_load(text) or {}).get('camera_name', 'camera')
            result = _run_refine(args, camera, out)
            _write_camera(result.camera, args.output, name, out)
    except (CalibrationError, CameraModelError, OSError) as exc:
        print(f'calibrate_camera: error: {exc}', file=sys.stderr)
        return 1
    return 0


def main(argv=None):
    """Console-script entry point."""
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
