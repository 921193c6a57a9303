# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Shared core: the layer every other sub-package builds on.

Rigid transforms and pose buffers, the spatial grid, the array description, the microphone type every
stage passes on, diagnostics bookkeeping, the shipped files and process set-up.  Imports nothing else of
the package.
"""
