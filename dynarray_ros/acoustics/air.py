# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The air the sound travels through: the speed of sound every delay of the localizer is computed with.

Why: a delay is a path difference over ``c``. A speed of sound 1.5 % off (about 9 degC of air temperature)
scales every modelled range difference by 1.5 %, 5-7 cm on the 3-5 m paths of a room, and the pairs'
shells no longer meet in one point (``bench/model_mismatch.py``: the mean 3D error with two wireless
microphones grows from 0.03 m to 0.23-0.26 m). The array file's ``speed_of_sound`` is fixed when the file
is written; ``AirSettings`` lets the node that runs the localizer take ``c`` from the air temperature at
start-up instead (a ROS parameter ``air.temperature``, e.g. from a thermometer in a launch file).
"""

from dataclasses import dataclass
from typing import ClassVar

from dynarray_ros.core.geometry import speed_of_sound
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

#: degC: the coldest and warmest air a room-acoustics robot is expected to work in
TEMPERATURE_RANGE_C = (-40.0, 60.0)


@dataclass(frozen=True)
class AirSettings:
    """Tunables of the propagation medium (array file section ``tuning.air``)."""

    SECTION: ClassVar[str] = 'air'
    use_temperature: bool = tunable(False, "compute the speed of sound from temperature (331.3 sqrt(1 + T / "
                                           "273.15) m/s) instead of the array file's speed_of_sound")
    temperature: float = tunable(20.0, 'air temperature, used when use_temperature is on', 'degC',
                                 lo=TEMPERATURE_RANGE_C[0], hi=TEMPERATURE_RANGE_C[1])

    estimate_speed: bool = tunable(False, 'refine the sources at several speeds of sound around that one and '
                                          'keep the best-scoring (acoustics.speed_search)')
    speed_range: float = tunable(0.03, 'largest relative deviation from the speed of sound searched (0.03: '
                                       '+-3 %, about +-17 degC)', lo=OPEN_MARGIN, hi=0.2)
    speed_step: float = tunable(0.0075, 'relative spacing of the speeds searched (the best is then refined '
                                        'by a parabola through its neighbours)', lo=OPEN_MARGIN, hi=0.2)

    def __post_init__(self):
        """Check every field against its declaration, then that the step fits the range."""
        check_settings(self)
        if self.speed_step > self.speed_range:
            raise ValueError(f'speed_step {self.speed_step:g} exceeds speed_range {self.speed_range:g}')

    def speed_of_sound(self, configured) -> float:
        """Speed of sound in m/s: from ``temperature`` when ``use_temperature``, else ``configured`` (m/s)."""
        if self.use_temperature:
            return speed_of_sound(self.temperature)
        return float(configured)
