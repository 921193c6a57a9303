# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Simulated worlds for tests, benches, the simulator node and the demo.

The acoustic room simulator, the camera renderer and the scenario the simulator node and the demo play.
Runtime code never imports it.
"""
