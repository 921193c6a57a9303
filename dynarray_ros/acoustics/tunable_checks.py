# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Range checks of a settings dataclass built directly in code (not through ``core.tunables``' readers)."""

from dynarray_ros.core.tunables import check_value, tunables_of


def check_fields(settings):
    """
    Raise ``TunableError`` (a ``ValueError``) naming the first field of ``settings`` outside its declaration.

    ``settings_from_mapping`` and ``settings_with`` check the values they are given; a dataclass made by
    calling it (``LikelihoodSettings(n_delays=1)``) is checked by this, from its ``__post_init__``.
    """
    for name, default, meta in tunables_of(settings):
        value = getattr(settings, name)
        if check_value(name, value, default, meta) != value:
            raise ValueError(f'{name}: {value!r} is not of the declared type')
