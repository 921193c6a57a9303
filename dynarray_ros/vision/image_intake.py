# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Which received images and camera_infos a mic_localizer takes: copies dropped, images held for intrinsics.

A camera that republishes (or two publishers of one camera on the topic) can deliver the same message twice: a
copy is recognised by its key (stamp in ns and frame) among the `SEEN_COPIES` most recent ones and dropped
before it is decoded. `camera_info_intrinsics` picks the intrinsics of a camera_info: K and D for raw images,
P's left 3x3 and no distortion for rectified ones. A camera_info with the intrinsics already in use changes
nothing. Images that arrive before the first usable camera model wait (at most `HELD_IMAGES`, the oldest is
given up beyond that) and are handed back when the camera model is set. Not thread-safe by itself: the node
sets the camera and holds images under its own lock.
"""

from collections import deque
from typing import Any, Hashable, List, Optional, Tuple

import numpy as np

#: recent image / camera_info keys remembered to drop a copy of a message already taken
SEEN_COPIES = 200
#: images held while no camera_info has arrived yet
HELD_IMAGES = 10


def camera_info_intrinsics(info: dict, rectified: bool) -> Tuple[dict, Hashable, bool]:
    """
    Pick the intrinsics of a camera_info dict (`ros.codecs.camera_info.camera_info_to_dict` keys).

    Returns ``(info for CameraModel.from_camera_info, key of the intrinsics, distorted)``. Raw images
    (``rectified`` False) use ``k`` and ``d`` as given. Rectified images use P's left 3x3 as ``k`` and no
    distortion; ``distorted`` then tells that the camera_info's ``d`` has a non-zero coefficient, which
    a rectified image no longer has (the caller warns). Raises ValueError for a P that is not 12 values
    with a positive focal length.
    """
    if not rectified:
        key = (info['width'], info['height'], tuple(info['k']), tuple(info['d']), info['distortion_model'])
        return info, key, False
    p = np.asarray(info['p'], dtype=float)
    if p.shape != (12,) or not (p[0] > 0 and p[5] > 0):
        raise ValueError(f'rectified images need a projection matrix P (12 values, fx, fy > 0), got {p}')
    k = p.reshape(3, 4)[:, :3].ravel().tolist()
    rect = dict(info, k=k, d=[], distortion_model='plumb_bob')
    distorted = bool(np.any(np.asarray(info['d'], dtype=float) != 0.0))
    return rect, (info['width'], info['height'], tuple(k)), distorted


class RecentKeys:
    """The last ``size`` keys seen: tells whether a key is new (and remembers it)."""

    def __init__(self, size: int):
        self._keys = deque(maxlen=size)

    def first_time(self, key: Hashable) -> bool:
        """Tell whether ``key`` is not among the recent ones; a new key is remembered."""
        if key in self._keys:
            return False
        self._keys.append(key)
        return True


class ImageIntake:
    """
    Copies dropped, the camera model in use, images held until the first one (module docstring).

    Parameters
    ----------
    seen : int
        Keys remembered per kind of message (images, camera_infos).
    held : int
        Images held at most while there is no camera model.

    """

    def __init__(self, seen: int = SEEN_COPIES, held: int = HELD_IMAGES):
        self.images = RecentKeys(seen)
        self.infos = RecentKeys(seen)
        self.camera = None        # the camera model in use (None: no usable camera_info yet)
        self.camera_key = None    # what identifies its intrinsics (compared with each new camera_info)
        self._held = deque(maxlen=held)

    @property
    def max_held(self) -> int:
        """Images held at most while there is no camera model."""
        return self._held.maxlen

    def new_camera_info(self, key: Hashable, intrinsics: Hashable) -> bool:
        """Tell whether a camera_info (``key``: stamp ns, frame) is no copy and brings new ``intrinsics``."""
        return self.infos.first_time(key) and intrinsics != self.camera_key

    def set_camera(self, camera: Any, intrinsics: Hashable) -> List[Any]:
        """Use ``camera`` from now on; return the images held until now (oldest first), no longer held."""
        self.camera, self.camera_key = camera, intrinsics
        held = list(self._held)
        self._held.clear()
        return held

    def hold(self, image: Any) -> Tuple[Any, Optional[Any]]:
        """
        Take an image under the camera model in use: ``(camera, given up)``.

        With no camera model yet the image is held and ``camera`` is None; ``given up`` is the oldest
        held image dropped to make room for it (else None).
        """
        if self.camera is not None:
            return self.camera, None
        dropped = self._held[0] if len(self._held) == self._held.maxlen else None
        self._held.append(image)
        return None, dropped
