# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``microphones_progress`` message (std_msgs/Header) and its promise about ``microphones``.

After every image it has finished, a mic_localizer publishes a Header whose ``stamp`` is that image's
stamp. ``microphones`` and ``microphones_progress`` are different topics, so a subscriber may receive the
progress of an image before the MarkerArray that image produced. To let it wait for exactly what it is
promised, the progress ``frame_id`` is the world frame followed by `PROMISE_SUFFIX` when a ``microphones``
MarkerArray stamped with the same stamp was published before this progress; the plain world frame when
the image produced none. ``#`` is not allowed in frame names, so no real frame carries the suffix, and a
progress publisher that knows nothing of it (plain frame_id) promises nothing.
"""

from std_msgs.msg import Header

from dynarray_ros.ros.codecs.stamps import to_time

PROMISE_SUFFIX = '#microphones'


def progress_header(stamp, world_frame, promised):
    """Return the progress Header of an image: ``stamp`` (any form `stamps.to_time` takes), ``promised``."""
    return Header(stamp=to_time(stamp), frame_id=world_frame + (PROMISE_SUFFIX if promised else ''))


def promises_microphones(header):
    """Tell whether a progress Header says a ``microphones`` MarkerArray of its stamp was published first."""
    return header.frame_id.endswith(PROMISE_SUFFIX)
