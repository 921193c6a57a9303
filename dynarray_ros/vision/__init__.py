# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The camera path, from images to wireless microphone positions.

Image encodings, the camera model, fiducial detection (:mod:`.dictionaries`, :mod:`.fiducial_detection`
with its small-tag decoding :mod:`.marker_decoding` and the corner fits :mod:`.corner_refinement` and
:mod:`.pattern_fit`), marker pose and its uncertainty, microphone tracking,
:class:`~dynarray_ros.vision.mic_localization.MicLocalizer` (the whole pipeline) and microphone
discovery.  Imports core; never acoustics or calibration.
"""
