# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The parameter tables of the fusion and microphone-localizer nodes: name, default, meaning, range.

Each node declares its table with ``node_base.declare_parameters``; ``read_only`` parameters are read once
at start-up, the others may be changed while the node runs (read where they are used).  The tunables of the
core stages are not listed here: each node declares them from their settings dataclasses
(``settings_parameters.declare_settings``) as ``<section>.<field>``.
"""

from dynarray_ros.core.geometry import POSE_TIME_JUMP_S
from dynarray_ros.core.microphone import ROBOT_MIC_SIGMA_M
from dynarray_ros.core.stall_watch import DEFAULT_STALL_TIMEOUT_S
from dynarray_ros.core.timeline import DEFAULT_CONFIRM
from dynarray_ros.ros.codecs.evidence_grid import INTENSITY_MODES
from dynarray_ros.ros.image_input import CAMERA_PARAMETERS
from dynarray_ros.ros.node_base import ARRAY_FILE, ParameterSpec as P
from dynarray_ros.ros.pose_input import POSE_TYPE

#: packets the fusion node queues by default: 200 packets of the shipped array file (2048 samples at
#: 11025 Hz) are 37 s of audio: a live robot's fusion lags its microphones by at most that much
LIVE_PACKET_QUEUE = 200
#: wall s an image may wait for the corner fits by default: a live robot uses recent images, not a backlog
LIVE_IMAGE_LAG_S = 1.0
#: bytes of samples the fusion queue holds by default: 2000 packets of the shipped array (32 KiB each),
#: 4 of the largest packets the codec takes (2**20 samples x 4 channels x 4 bytes)
LIVE_PACKET_QUEUE_BYTES = 64 << 20
#: bytes of data an audio packet may carry: 1 s of 64 float32 channels at 16 kHz
MAX_PACKET_BYTES = 4 << 20
#: wall s a packet waits for an image progress that does not reach its stamp (a camera clock behind)
LIVE_PROGRESS_TIMEOUT_S = 5.0
#: markers read from one ``microphones`` MarkerArray: far more than any array has microphones
MAX_MARKERS = 256
#: bytes of decoded images the mic_localizer queue holds by default: 20 frames of 1920x1080 mono8
LIVE_IMAGE_QUEUE_BYTES = 40 << 20
#: bytes of data an image may carry: a 4K UHD rgb8 frame (3840 x 2160 x 3) is 24.9 MB
MAX_IMAGE_BYTES = 32 << 20

#: the rules on time and stalls every node that takes stamped input shares
TIME_PARAMETERS = (
    P('time_jump', POSE_TIME_JUMP_S, 'A stamp more than this ahead of (or, for odometry, older than the '
      'buffered span behind) its input\'s newest one is a clock jump: refused and counted until '
      '`time_confirm` consistent ones confirm a new timeline, then the input re-anchors on it (s).',
      0.1, 3600.0, True),
    P('time_confirm', DEFAULT_CONFIRM, 'Consecutive consistent stamps that confirm a new timeline (a '
      'replay that looped, a restarted simulator); a single absurd stamp never moves an input.', 1, 100,
      True),
    P('stall_timeout', DEFAULT_STALL_TIMEOUT_S, 'Input received but none used for this wall time raises '
      'the status to ERROR with the reason (s).', 0.5, 3600.0),
)

#: the ``evidence_intensity`` values (`ros.codecs.evidence_grid.INTENSITY_MODES`), listed for the text
_INTENSITY_TEXT = ('What `evidence_grid` carries in its intensity field: "probability" (the occupancy '
                   'probability), "log_odds" (the raw log-odds, which keep their contrast where '
                   'probabilities saturate at 1) or "relative" (log-odds over the grid maximum, clipped to '
                   '[0, 1]).')

SOURCE_LOCALIZER = (
    ARRAY_FILE,
    POSE_TYPE,
    P('mic_timeout', 2.0, 'A wireless microphone position is used for a packet when it was seen within '
      'this many seconds of the packet stamp (s).', 0.0, 3600.0),
    P('odom_tolerance', 0.1, 'A packet stamp may lie this far outside the buffered odometry and still take '
      'the nearest pose (s).', 0.0, 10.0, True),
    P('odom_wait', 1.0, 'Wall time a packet waits for odometry that covers its stamp before it is processed '
      'with what is there (s).', 0.0, 30.0),
    P('mic_wait', 2.0, 'When `microphones_progress` has a publisher, a packet waits until the images up to '
      'its stamp are processed, as long as that progress last advanced less than this wall time ago (s).',
      0.0, 60.0),
    P('robot_mic_sigma', ROBOT_MIC_SIGMA_M, 'Position uncertainty of robot-mounted microphones (m).',
      0.0, 1.0),
    P('min_log_likelihood', 0.0, 'Acceptance threshold on the best cluster\'s combined log-likelihood L_c '
      'before `source` is published (`extraction.min_log_likelihood` instead leaves clusters below it out '
      'of `sources` as well).', -1e9, 1e12),
    P('evidence_period', 1.0, 'Minimum time between two `evidence_grid` clouds, of packet stamps and of '
      'wall time (s).', 0.0, 3600.0),
    P('evidence_threshold', 0.6, 'Cells with a probability above this go into `evidence_grid`.', 0.0, 1.0),
    P('queue_size', LIVE_PACKET_QUEUE, 'Packets buffered between the subscription and the worker; beyond '
      'this the oldest are dropped and counted (bounds the lag when fusion cannot keep up; a replay that '
      'must process every packet sets it deep, see config/replay.yaml).', 1, 1000000),
    P('audio_qos_depth', 200, 'Depth of the reliable `audio` subscription.', 10, 100000, True),
    P('diagnostics_period', 1.0, 'Wall time between two /diagnostics messages (s).', 0.05, 60.0, True),
    P('warning_period', 5.0, 'A warning of one kind is logged at most this often (wall s); the number '
      'suppressed in between is given with the next one.', 0.0, 3600.0),
    P('persist_path', '', 'File the evidence grid is saved to (atomically, every `persist_period` and at '
      'shutdown) and restored from at start; empty: no persistence.', read_only=True),
    P('persist_period', 30.0, 'Wall time between two saves of the evidence grid (s).', 0.1, 86400.0),
    P('rate_window', 10.0, 'Gap-free stream time over which the sample rate implied by the audio stamps is '
      'compared with the array file\'s (s).', 0.5, 3600.0, True),
    P('evidence_intensity', 'probability', _INTENSITY_TEXT, choices=INTENSITY_MODES),
    P('max_sources', 10, 'Clusters shown in `sources`.', 1, 1000),
    *TIME_PARAMETERS,
    P('queue_bytes', LIVE_PACKET_QUEUE_BYTES, 'Bytes of samples the packet queue holds; beyond, the oldest '
      'packets are dropped and counted (`queue drops`).', 1 << 16, 1 << 40),
    P('max_packet_bytes', MAX_PACKET_BYTES, 'An `audio` packet with more data bytes than this is refused '
      'before it is decoded (`bad audio packets`).', 1 << 10, 1 << 31),
    P('progress_timeout', LIVE_PROGRESS_TIMEOUT_S, 'Wall time a packet waits for a live '
      '`microphones_progress` that does not reach its stamp; then packets go on without waiting until the '
      'progress covers one again (`image progress timeouts`).', 0.0, 3600.0),
    P('max_markers', MAX_MARKERS, 'Markers read from one `microphones` MarkerArray (the rest ignored); an '
      'array of more than 1024 serialised bytes per allowed marker is refused unread (`marker arrays '
      'capped`).', 1, 100000),
)

MIC_LOCALIZER = (
    ARRAY_FILE,
    POSE_TYPE,
    *CAMERA_PARAMETERS,
    P('odom_tolerance', 0.1, 'An image stamp may lie this far outside the buffered odometry and still take '
      'the nearest pose (s).', 0.0, 10.0, True),
    P('odom_wait', 1.0, 'Wall time an image waits for odometry covering its stamp (s).', 0.0, 30.0),
    P('queue_size', 100, 'Images waiting for processing; beyond this the oldest is dropped and counted.',
      1, 1000),
    P('max_image_lag', LIVE_IMAGE_LAG_S, 'An image that waited longer than this for the worker (wall s) is '
      'skipped, counted, while a newer one waits: bounds the lag when processing cannot keep up with the '
      'camera. 0: never (every image is processed, as a replay needs for reproducible results, see '
      'config/replay.yaml).', 0.0, 3600.0),
    P('diagnostics_period', 1.0, 'Wall time between two /diagnostics messages (s).', 0.05, 60.0, True),
    P('warning_period', 5.0, 'A warning of one kind is logged at most this often (wall s); the number '
      'suppressed in between is given with the next one.', 0.0, 3600.0),
    *TIME_PARAMETERS,
    P('queue_bytes', LIVE_IMAGE_QUEUE_BYTES, 'Bytes of decoded images waiting for processing (and of images '
      'held before the first camera_info); beyond, the oldest are dropped and counted.', 1 << 20, 1 << 40),
    P('max_image_bytes', MAX_IMAGE_BYTES, 'An image with more data bytes than this (or more pixels than '
      'this at one byte each) is refused before it is held or decoded (`oversize images`).', 1 << 10,
      1 << 32),
)
