# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The audio path, from packets to sound sources.

GCC-PHAT of every microphone pair, the spatial likelihood on the grid, the floor-reflection evidence,
the log-odds evidence grid, source extraction and sub-cell refinement, stream inclusion, what a
microphone geometry can resolve, and persistence of the grid.
:class:`~dynarray_ros.acoustics.source_localization.SourceLocalizer` is the whole pipeline.  Imports core
and audio; never vision.
"""
