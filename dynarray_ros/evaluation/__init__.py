# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The paper's evaluation, simulated end to end through the runtime code.

Random scenes of section IV.B, the experiments of section IV and the microphone-position error analysis
of section III.B.1.  Built on simulation; runtime code never imports it.
"""
