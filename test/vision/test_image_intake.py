# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""vision.image_intake: copies dropped by key, images held until the first camera model."""

from dynarray_ros.vision.image_intake import ImageIntake, RecentKeys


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
