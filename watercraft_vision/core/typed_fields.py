"""Field types of the parameter dataclasses, checked at construction.

The presets' dataclasses (``WaterParams``, ``ObstacleParams``, ``HorizonParams``) are built
from Python, configuration dictionaries and study tools' ``--set-param``, none of which
types its values: the string ``'false'`` for a bool option is truthy and would switch the
option on, a float where a count is expected ends in a slice error three calls later.  A
value of the wrong type is refused with the field's name, never converted (the nodes' own
idiom, ``watercraft_msgs_py.params``): an integer is accepted for a float, nothing else.
"""

from dataclasses import fields
import numbers
import types
import typing

import numpy as np


def check_field_types(instance):
    """Raise TypeError unless every field of the dataclass ``instance`` has its type.

    Annotations understood: ``bool``, ``int``, ``float``, ``str``, ``tuple`` (and
    ``Tuple[...]``: a tuple or list), ``Literal[...]``, unions (``X | None``); any other
    annotation is not checked.
    """
    cls = type(instance)
    hints = typing.get_type_hints(cls)
    for field in fields(instance):
        expected = hints.get(field.name)
        value = getattr(instance, field.name)
        if expected is not None and not _matches(value, expected):
            raise TypeError(f'{cls.__name__}.{field.name} must be {_describe(expected)}, '
                            f'got {value!r} ({type(value).__name__})')


def _members(expected):
    origin = typing.get_origin(expected)
    if origin is typing.Union or origin is types.UnionType:
        return typing.get_args(expected)
    return None


def _matches(value, expected):
    members = _members(expected)
    if members is not None:
        return any(_matches(value, member) for member in members)
    origin = typing.get_origin(expected)
    if origin is typing.Literal:
        return value in typing.get_args(expected)
    if expected is type(None):
        return value is None
    if expected is bool:
        return isinstance(value, (bool, np.bool_))
    if expected is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if expected is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if expected is str:
        return isinstance(value, str)
    if expected is tuple or origin is tuple:
        return isinstance(value, (tuple, list))
    return True


def _describe(expected):
    members = _members(expected)
    if members is not None:
        return ' or '.join(_describe(member) for member in members)
    if typing.get_origin(expected) is typing.Literal:
        return 'one of ' + ', '.join(repr(v) for v in typing.get_args(expected))
    if expected is type(None):
        return 'None'
    if expected is float:
        return 'a number'
    if expected is tuple or typing.get_origin(expected) is tuple:
        return 'a sequence'
    return f'a{"n" if expected is int else ""} {getattr(expected, "__name__", expected)}'
