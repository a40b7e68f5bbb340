"""Exception types raised by volexplore.

Every error caused by bad user input is a subclass of :class:`VolexploreError`
(itself a :class:`ValueError`), so callers can catch one type.  Messages name
the offending input and say what is wrong with it.
"""


class VolexploreError(ValueError):
    """Base class of all input errors raised by volexplore."""


class SceneError(VolexploreError):
    """A scene file or builtin scene name cannot be loaded (missing, corrupt, empty)."""


class MapFileError(VolexploreError):
    """A saved map file is missing, unreadable or not a volexplore map."""


class ConfigError(VolexploreError):
    """A configuration value or TOML file is invalid (unknown key, wrong type, bad value)."""


class InputError(VolexploreError):
    """An array argument (depth image, pose, points) has the wrong shape, dtype or values."""


def check_number(name: str, value, *, minimum: float = 0.0, strict: bool = True) -> float:
    """``value`` as a finite float ``> minimum`` (``>= minimum`` unless ``strict``), else
    an :class:`InputError` naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    ok = number > minimum if strict else number >= minimum
    if not (number == number and abs(number) != float("inf") and ok):
        relation = ">" if strict else ">="
        raise InputError(f"{name} must be a finite number {relation} {minimum:g}, got {value!r}")
    return number
