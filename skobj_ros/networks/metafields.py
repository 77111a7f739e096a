"""
Validation of checkpoint metadata fields, shared by the checkpoint and the families.

Each model family (:mod:`skobj_ros.families`) checks its own settings with
these helpers, so every metadata error reads the same way and is the one
:class:`CheckpointError` whichever family raised it.
"""

import math
from typing import Any, NoReturn, Optional, Sequence, Tuple, TypeVar

T = TypeVar('T')


class CheckpointError(ValueError):
    """
    A checkpoint cannot be used; ``str(e)`` is one line meant for users.

    ``field`` names the metadata field a caller's expectation contradicts
    (``checkpoint.check_expectations``), so a caller can name what set the
    expectation; None for every other failure.
    """

    def __init__(self, message: str, field: Optional[str] = None) -> None:
        super().__init__(message)
        self.field = field


def fail(name: str, value: Any, requirement: str) -> NoReturn:
    """Raise the one-line error of a field that is not ``requirement``."""
    raise CheckpointError(f'metadata field {name!r} must be {requirement}, got {value!r}')


def is_int(value: Any) -> bool:
    """Return whether ``value`` is an int (a bool is not)."""
    return isinstance(value, int) and not isinstance(value, bool)


def int_field(name: str, value: Any, low: int, high: int) -> int:
    """Return ``value`` if it is an integer in [low, high], else raise."""
    if not is_int(value) or not low <= value <= high:
        fail(name, value, f'an integer in [{low}, {high}]')
    return value


def float_field(name: str, value: Any, low: float, high: float, low_open: bool = False) -> float:
    """Return ``value`` as a float if it is a finite number in the range, else raise."""
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and low <= value <= high
          and not (low_open and value == low))
    if not ok:
        bracket = '(' if low_open else '['
        fail(name, value, f'a number in {bracket}{low}, {high}]')
    return float(value)


def choice_field(name: str, value: T, choices: Sequence[Any]) -> T:
    """Return ``value`` if it is one of ``choices``, else raise."""
    if value not in choices:
        fail(name, value, f'one of {choices}')
    return value


def names_field(name: str, value: Any, allow_empty: bool) -> Tuple[str, ...]:
    """Return ``value`` as a tuple of unique non-empty strings, else raise."""
    ok = (isinstance(value, (list, tuple))
          and all(isinstance(v, str) and v.strip() for v in value)
          and len(set(value)) == len(value)
          and (allow_empty or len(value) > 0))
    if not ok:
        fail(name, value, 'a list of unique non-empty strings'
             + ('' if allow_empty else ' (at least one)'))
    return tuple(value)


def ints_field(name: str, value: Any, length: int, low: int, high: int) -> Tuple[int, ...]:
    """Return ``value`` as a tuple of ``length`` integers in [low, high], else raise."""
    ok = (isinstance(value, (list, tuple)) and len(value) == length
          and all(is_int(v) and low <= v <= high for v in value))
    if not ok:
        fail(name, value, f'{length} integers in [{low}, {high}]')
    return tuple(value)
