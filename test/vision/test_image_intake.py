# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""vision.image_intake: copies dropped by key, images held until the first camera model, intrinsics."""

import pytest

from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.image_intake import camera_info_intrinsics, ImageIntake, RecentKeys


def test_recent_keys_recognise_a_copy_among_the_last_ones():
    keys = RecentKeys(2)
    assert keys.first_time((1, 'cam')) and not keys.first_time((1, 'cam'))
    assert keys.first_time((1, 'other'))         # the frame is part of the key
    assert keys.first_time((2, 'cam'))           # size 2: (1, 'cam') is forgotten
    assert keys.first_time((1, 'cam'))


def test_camera_infos_count_once_and_only_with_new_intrinsics():
    intake = ImageIntake()
    assert intake.new_camera_info((1, 'cam'), 'K1')
    assert not intake.new_camera_info((1, 'cam'), 'K1')      # the copy from the other subscription
    intake.set_camera('model1', 'K1')
    assert not intake.new_camera_info((2, 'cam'), 'K1')      # the intrinsics in use
    assert intake.new_camera_info((3, 'cam'), 'K2')
    assert intake.camera == 'model1' and intake.camera_key == 'K1'


def test_images_wait_for_the_first_camera_model_and_the_oldest_is_given_up():
    intake = ImageIntake(held=2)
    assert intake.max_held == 2
    assert intake.hold('img1') == (None, None)
    assert intake.hold('img2') == (None, None)
    assert intake.hold('img3') == (None, 'img1')            # full: the oldest is given up
    assert intake.set_camera('model', 'K') == ['img2', 'img3']
    assert intake.hold('img4') == ('model', None)           # with a camera model: not held
    assert intake.set_camera('model2', 'K2') == []
    assert intake.images.first_time((5, 'cam')) and not intake.images.first_time((5, 'cam'))


def _info(d=(0.0, 0.0, 0.0, 0.0, 0.0)):
    return {'width': 640, 'height': 480, 'k': [500.0, 0, 320, 0, 500, 240, 0, 0, 1], 'd': list(d),
            'r': [1.0, 0, 0, 0, 1, 0, 0, 0, 1], 'p': [480.0, 0, 322, 0, 0, 481, 238, 0, 0, 0, 1, 0],
            'distortion_model': 'plumb_bob', 'frame_id': 'cam', 'stamp_ns': 1}


def test_raw_images_use_k_and_d_as_given():
    info = _info(d=(-0.2, 0.05, 0, 0, 0))
    out, key, distorted = camera_info_intrinsics(info, rectified=False)
    assert out is info and not distorted
    assert key == (640, 480, tuple(info['k']), tuple(info['d']), 'plumb_bob')


def test_rectified_images_use_p_without_distortion():
    out, key, distorted = camera_info_intrinsics(_info(), rectified=True)
    assert out['k'] == [480.0, 0, 322, 0, 481, 238, 0, 0, 1] and out['d'] == [] and not distorted
    assert key == (640, 480, tuple(out['k']))
    camera = CameraModel.from_camera_info(out)
    assert camera.K[0, 0] == 480.0 and camera.K[1, 2] == 238.0 and not camera.D.any()


def test_rectified_with_a_distorted_camera_info_is_told():
    out, _, distorted = camera_info_intrinsics(_info(d=(-0.2, 0.05, 0, 0, 0)), rectified=True)
    assert distorted and out['d'] == []


@pytest.mark.parametrize('p', [[0.0] * 12, [480.0, 0, 322, 0, 0, 481, 238, 0, 0, 0, 1], []])
def test_rectified_needs_a_projection_matrix(p):
    with pytest.raises(ValueError, match='projection matrix P'):
        camera_info_intrinsics(dict(_info(), p=p), rectified=True)
