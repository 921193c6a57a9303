# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Audio streams: packet layout, capture clock, stream health.

The byte layout of one packet, the clock that stamps captured blocks, and the health of a stream judged
from its stamps.  Imports only :mod:`dynarray_ros.core`.
"""
