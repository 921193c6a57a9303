# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Tunables: settings dataclasses whose fields carry their unit, range and meaning.

Each processing stage groups its tunables in a frozen dataclass whose fields are declared with
:func:`tunable`.  The same declaration serves every way a user can set them:

- an optional section of the array file (``tuning: {<section>: {<field>: value}}``), read with
  :func:`settings_from_mapping`, which refuses an unknown key or a bad value with a message naming it;
- ROS parameters ``<section>.<field>`` that a node declares from :func:`tunables_of` (range, description,
  read-only flag), then applies with :func:`settings_with`;
- a dataclass built directly in code (``LikelihoodSettings(n_delays=1)``): its ``__post_init__`` calls
  :func:`check_settings`, then checks only the relations between fields (e.g. a band's low edge below its
  high edge).

A field's value is one of: ``bool``, ``int``, ``float``, ``str`` (optionally from ``choices``) or a tuple
of floats of fixed length (``length``).  Ranges are inclusive: a field that must be above a bound
declares the bound plus :data:`OPEN_MARGIN`.  Numbers may be numpy scalars; they are stored as ``int`` or
``float``.
"""

from dataclasses import dataclass, field, fields, is_dataclass, replace
import math
import numbers
from typing import Any, Mapping, Optional, Sequence, Tuple


#: how far inside an open bound (> 0, < 0.5 ...) an inclusive range stops: below any setting's resolution
OPEN_MARGIN = 1e-6


class TunableError(ValueError):
    """A setting has an unknown name or a bad value; the message starts with its key."""


@dataclass(frozen=True)
class Tunable:
    """What one settings field accepts and means (stored in the dataclass field's metadata)."""

    doc: str
    unit: str = ''
    lo: Optional[float] = None
    hi: Optional[float] = None
    choices: Optional[Tuple[str, ...]] = None
    length: Optional[int] = None
    start_only: bool = True

    def describe(self) -> str:
        """One line for a parameter description: meaning, unit, range or choices."""
        parts = [self.doc]
        if self.unit:
            parts.append(f'[{self.unit}]')
        if self.choices:
            parts.append('one of ' + ', '.join(self.choices))
        elif self.lo is not None or self.hi is not None:
            parts.append(f'range {_fmt(self.lo)} .. {_fmt(self.hi)}')
        return ' '.join(parts)


def _fmt(v):
    return '-inf' if v is None else f'{v:g}'


def tunable(default, doc: str, unit: str = '', lo=None, hi=None, choices: Optional[Sequence[str]] = None,
            start_only: bool = True):
    """
    Declare one field of a settings dataclass, with its meaning, unit and range.

    ``start_only`` fields are read once when the stage is built (a node declares them read-only).
    A tuple default fixes the length of the tuple the field accepts.  Example::

        band_hz: Tuple[float, float] = tunable((300.0, 3000.0), 'frequency band', 'Hz', lo=0, hi=1e5)
    """
    length = len(default) if isinstance(default, tuple) else None
    meta = Tunable(doc=doc, unit=unit, lo=None if lo is None else float(lo),
                   hi=None if hi is None else float(hi), choices=tuple(choices) if choices else None,
                   length=length, start_only=start_only)
    return field(default=default, metadata={'tunable': meta})


def tunables_of(cls) -> Tuple[Tuple[str, Any, Tunable], ...]:
    """``(name, default, Tunable)`` of every tunable field of a settings dataclass (class or instance)."""
    if not is_dataclass(cls):
        raise TypeError(f'{cls!r} is not a settings dataclass')
    return tuple((f.name, f.default, f.metadata['tunable']) for f in fields(cls) if 'tunable' in f.metadata)


def check_value(key: str, value, default, meta: Tunable):
    """Return ``value`` converted to the field's type, or raise :class:`TunableError` naming ``key``."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TunableError(f'{key}: must be true or false, got {value!r}')
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != meta.length:
            raise TunableError(f'{key}: must be a list of {meta.length} numbers, got {value!r}')
        return tuple(_number(f'{key}[{i}]', v, meta, float) for i, v in enumerate(value))
    if isinstance(default, int):
        if _is_number(value) and not isinstance(value, numbers.Integral) and float(value).is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise TunableError(f'{key}: must be an integer, got {value!r}')
        return _number(key, value, meta, int)
    if isinstance(default, float):
        return _number(key, value, meta, float)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TunableError(f'{key}: must be a string, got {value!r}')
        if meta.choices and value not in meta.choices:
            raise TunableError(f'{key}: must be one of {", ".join(meta.choices)}, got {value!r}')
        return value
    raise TypeError(f'{key}: unsupported default type {type(default).__name__}')


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(key, value, meta, kind):
    if not _is_number(value):
        raise TunableError(f'{key}: must be a number, got {value!r}')
    value = kind(value)
    if not math.isfinite(value):
        raise TunableError(f'{key}: must be finite, got {value}')
    if (meta.lo is not None and value < meta.lo) or (meta.hi is not None and value > meta.hi):
        raise TunableError(f'{key}: {value:g} is outside {_fmt(meta.lo)} .. {_fmt(meta.hi)}'
                           + (f' {meta.unit}' if meta.unit else ''))
    return value


def check_settings(settings):
    """
    Check every tunable field of a settings instance against its declaration; store the converted values.

    The first call of each settings dataclass's ``__post_init__``: an int in a float field becomes a
    float, a list in a tuple field a tuple of floats, a numpy scalar a Python number (``object.__setattr__``,
    so frozen dataclasses too).  Raises :class:`TunableError` naming the first field whose value its
    declaration refuses.
    """
    if isinstance(settings, type):
        raise TypeError(f'check_settings needs a settings instance, got the class {settings.__name__}')
    for name, default, meta in tunables_of(settings):
        object.__setattr__(settings, name, check_value(name, getattr(settings, name), default, meta))


def settings_with(settings, values: Mapping[str, Any], section: str = ''):
    """
    Return a copy of ``settings`` (a settings dataclass instance) with ``values`` applied and checked.

    Raises :class:`TunableError` naming ``<section>.<key>`` for an unknown key or a bad value; the
    dataclass's own ``__post_init__`` checks (relations between fields) run on the result.
    """
    known = {name: (default, meta) for name, default, meta in tunables_of(settings)}
    changes = {}
    for key, value in values.items():
        where = f'{section}.{key}' if section else str(key)
        if key not in known:
            raise TunableError(f'{where}: unknown setting (known: {", ".join(sorted(known))})')
        default, meta = known[key]
        changes[key] = check_value(where, value, default, meta)
    try:
        return replace(settings, **changes)
    except (TypeError, ValueError) as exc:
        raise TunableError(f'{section}: {exc}' if section else str(exc)) from None


def settings_from_mapping(cls, values: Optional[Mapping[str, Any]], section: str = ''):
    """Build the settings dataclass ``cls`` from its defaults and ``values`` (see :func:`settings_with`)."""
    if values is None:
        values = {}
    if not isinstance(values, Mapping):
        raise TunableError(f'{section}: must be a mapping of settings, got {values!r}')
    return settings_with(cls(), values, section)


def settings_to_mapping(settings) -> dict:
    """Return the tunable fields of a settings instance as a plain dict (tuples as lists), e.g. for YAML."""
    out = {}
    for name, _, _ in tunables_of(settings):
        value = getattr(settings, name)
        out[name] = list(value) if isinstance(value, tuple) else value
    return out
