# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Which received images and camera_infos a mic_localizer takes: copies dropped, images held for intrinsics.

Each arriving image is screened (:meth:`ImageIntake.arrive`), in this order: more data than
``max_bytes`` (or more pixels than that) is refused before anything holds or decodes it (``oversize
images``); a stamp that jumps more than ``jump_s`` ahead of or behind the newest image is refused until
``confirm`` consistent ones re-anchor the stream (`core.timeline`; a looped replay: the copy memory is then
cleared, so the replayed images are no "copies"); a copy (the same stamp, frame and content, e.g. a camera
that republishes, or two publishers of one camera) among the `SEEN_COPIES` most recent images is dropped
(``images duplicated``); another image with a stamp already seen is taken and counted (``images with a
repeated stamp``). Content is compared by a CRC-32 of the data.

`camera_info_intrinsics` picks the intrinsics of a camera_info: K and D for raw images, P's left 3x3 and no
distortion for rectified ones. A camera_info is keyed by its content (those intrinsics), not its stamp: one
with the intrinsics in use changes nothing, any other is parsed (a refused one never hides a later valid
one with the same stamp). Images that arrive before the first usable camera model wait (at most
`HELD_IMAGES` and ``max_bytes`` bytes, the oldest are given up beyond that) and are handed back when the
camera model is set. Not thread-safe by itself: the node sets the camera and holds images under its own
lock.
"""

from collections import deque
from dataclasses import dataclass
from typing import Any, Hashable, List, Tuple
import zlib

import numpy as np

from dynarray_ros.core.timeline import DEFAULT_CONFIRM, REANCHOR, Timeline

#: recent image / camera_info keys remembered to drop a copy of a message already taken
SEEN_COPIES = 200
#: images held while no camera_info has arrived yet
HELD_IMAGES = 10
#: s of stamps an image may jump ahead of or behind the newest one before it is held for confirmation
IMAGE_TIME_JUMP_S = 5.0


@dataclass(frozen=True)
class Arrival:
    """What the intake says of an arriving image: ``take`` it; ``key`` and ``message`` to report."""

    take: bool
    key: str = ''
    message: str = ''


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
        Image keys remembered.
    held : int
        Images held at most while there is no camera model.
    jump_s : float
        s an image stamp may jump ahead or back before it is held for confirmation.
    confirm : int
        Consecutive consistent stamps that re-anchor the image stream.

    """

    def __init__(self, seen: int = SEEN_COPIES, held: int = HELD_IMAGES, jump_s: float = IMAGE_TIME_JUMP_S,
                 confirm: int = DEFAULT_CONFIRM):
        self._seen = int(seen)
        self.images = RecentKeys(seen)       # (stamp ns, frame, crc): copies
        self.stamps = RecentKeys(seen)       # (stamp ns, frame): repeated stamps
        self.timeline = Timeline('image', jump_s, jump_s, confirm)
        self.camera = None        # the camera model in use (None: no usable camera_info yet)
        self.camera_key = None    # what identifies its intrinsics (compared with each new camera_info)
        self._held = deque(maxlen=held)      # (image, bytes)
        self.held_bytes = 0

    @property
    def max_held(self) -> int:
        """Images held at most while there is no camera model."""
        return self._held.maxlen

    def new_camera_info(self, intrinsics: Hashable) -> bool:
        """Tell whether a camera_info brings ``intrinsics`` other than those in use (content is the key)."""
        return intrinsics != self.camera_key

    def arrive(self, stamp: float, stamp_ns: int, frame: str, data, width: int, height: int,
               max_bytes: int) -> Arrival:
        """Screen an image (stamp s and ns, frame, its data buffer, size in pixels; module docstring)."""
        nbytes = len(data)
        if nbytes > max_bytes or int(width) * int(height) > max_bytes:
            return Arrival(False, 'oversize images', f'image of {width}x{height} pixels and {nbytes} bytes '
                                                     f'refused: more than max_image_bytes ({max_bytes})')
        verdict = self.timeline.judge(stamp)
        if not verdict.take:
            return Arrival(False, 'image time jumps', f'image refused: {verdict.message}')
        if verdict.kind == REANCHOR:  # a replay looped: its images are no copies of the last round's
            self.images, self.stamps = RecentKeys(self._seen), RecentKeys(self._seen)
        crc = zlib.crc32(data)
        if not self.images.first_time((stamp_ns, frame, crc)):
            return Arrival(False, 'images duplicated', f'image at {stamp:.6f} s is a copy of one taken '
                           '(same stamp, frame and content): dropped')
        if not self.stamps.first_time((stamp_ns, frame)):
            return Arrival(True, 'images with a repeated stamp', f'image at {stamp:.6f} s has the stamp of '
                           'an earlier image but other content: taken (is the camera\'s clock stuck?)')
        if verdict.kind == REANCHOR:
            return Arrival(True, 'image re-anchors', verdict.message)
        return Arrival(True)

    def set_camera(self, camera: Any, intrinsics: Hashable) -> List[Any]:
        """Use ``camera`` from now on; return the images held until now (oldest first), no longer held."""
        self.camera, self.camera_key = camera, intrinsics
        held = [image for image, _ in self._held]
        self._held.clear()
        self.held_bytes = 0
        return held

    def hold(self, image: Any, nbytes: int = 0, max_bytes: float = float('inf')) -> Tuple[Any, List[Any]]:
        """
        Take an image of ``nbytes`` under the camera model in use: ``(camera, given up)``.

        With no camera model yet the image is held and ``camera`` is None; ``given up`` lists the oldest
        held images dropped to make room for it (`HELD_IMAGES` images, ``max_bytes`` bytes).
        """
        if self.camera is not None:
            return self.camera, []
        given_up = []
        while self._held and (len(self._held) == self._held.maxlen or self.held_bytes + nbytes > max_bytes):
            old, size = self._held.popleft()
            self.held_bytes -= size
            given_up.append(old)
        self._held.append((image, int(nbytes)))
        self.held_bytes += int(nbytes)
        return None, given_up
