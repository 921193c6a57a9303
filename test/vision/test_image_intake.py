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


def test_camera_infos_are_keyed_by_content_not_stamp():
    intake = ImageIntake()
    assert intake.new_camera_info('K0')                     # e.g. a K = 0 copy: parsed (and refused)
    assert intake.new_camera_info('K1')                     # the same stamp, valid: still new
    intake.set_camera('model1', 'K1')
    assert not intake.new_camera_info('K1')                 # the intrinsics in use, whatever the stamp
    assert intake.new_camera_info('K2')
    assert intake.camera == 'model1' and intake.camera_key == 'K1'


def test_images_wait_for_the_first_camera_model_and_the_oldest_is_given_up():
    intake = ImageIntake(held=2)
    assert intake.max_held == 2
    assert intake.hold('img1') == (None, [])
    assert intake.hold('img2') == (None, [])
    assert intake.hold('img3') == (None, ['img1'])          # full: the oldest is given up
    assert intake.set_camera('model', 'K') == ['img2', 'img3']
    assert intake.hold('img4') == ('model', [])             # with a camera model: not held
    assert intake.set_camera('model2', 'K2') == []


def test_held_images_stay_within_the_byte_budget():
    intake = ImageIntake(held=10)
    assert intake.hold('a', 400, max_bytes=1000) == (None, [])
    assert intake.hold('b', 400, max_bytes=1000) == (None, [])
    assert intake.hold('c', 700, max_bytes=1000) == (None, ['a', 'b'])
    assert intake.held_bytes == 700
    assert intake.set_camera('model', 'K') == ['c'] and intake.held_bytes == 0


def _arrive(intake, stamp, data=b'abc', frame='cam', size=(2, 2), max_bytes=1 << 20):
    return intake.arrive(stamp, int(round(stamp * 1e9)), frame, data, *size, max_bytes)


def test_oversize_images_are_refused_before_anything_else():
    intake = ImageIntake()
    a = _arrive(intake, 1.0, data=bytes(2000), size=(40, 50), max_bytes=1000)
    assert not a.take and a.key == 'oversize images' and '40x50' in a.message
    a = _arrive(intake, 1.0, data=b'x', size=(8000, 8000), max_bytes=1000)  # pixels count too
    assert not a.take and a.key == 'oversize images'
    assert _arrive(intake, 1.0).take                          # the stamp was not taken by the refusals


def test_copies_dropped_but_other_images_with_the_same_stamp_taken_and_counted():
    intake = ImageIntake()
    assert _arrive(intake, 1.0) == (a := _arrive(ImageIntake(), 1.0)) and a.take and not a.key
    copy = _arrive(intake, 1.0)
    assert not copy.take and copy.key == 'images duplicated'
    assert _arrive(intake, 1.0, frame='other').take           # the frame is part of the key
    same_stamp = _arrive(intake, 1.0, data=b'another image')
    assert same_stamp.take and same_stamp.key == 'images with a repeated stamp'


def test_an_image_stamp_jump_is_refused_and_a_looped_replay_re_anchors_without_copies():
    intake = ImageIntake(jump_s=5.0, confirm=3)
    for k in range(5):
        assert _arrive(intake, 100.0 + 2 * k, data=bytes([k])).take
    far = _arrive(intake, 1e9)
    assert not far.take and far.key == 'image time jumps' and 'ahead' in far.message
    assert _arrive(intake, 110.0, data=b'next').take         # good images go on at once
    # the replay loops back (10 s) to its first images: the same stamps and content as before
    outcomes = [_arrive(intake, 100.0 + 2 * k, data=bytes([k])) for k in range(3)]
    assert [o.take for o in outcomes] == [False, False, True]
    assert outcomes[2].key == 'image re-anchors' and 'behind' in outcomes[0].message
    assert _arrive(intake, 106.0, data=bytes([3])).take       # no longer a "copy" of the last round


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
