"""The YAML types of a training-config file's values, checked before TrainConfig sees them."""

from __future__ import annotations

import dataclasses
import typing

from dynaflow_drake.errors import UserInputError


def check_config_mapping(d: dict, cls, source: str) -> None:
    """Raise UserInputError naming `source` and the key unless each value of d has its field's type in
    `cls` (a TrainConfig-like dataclass; keys it lacks are left to its loader, `preset` is a name)."""
    hints = typing.get_type_hints(cls)
    for key, v in d.items():
        if key == "preset":
            _want(isinstance(v, str), source, key, "a preset name", v)
        elif key in hints:
            _check(v, hints[key], source, str(key))


def _check(v, t, source: str, key: str) -> None:
    if dataclasses.is_dataclass(t):  # e.g. model: a preset name or a mapping of DiTConfig fields
        _want(isinstance(v, (str, dict)), source, key, f"a preset name or a mapping of {t.__name__} fields", v)
        if isinstance(v, dict):
            hints = typing.get_type_hints(t)
            for k, x in v.items():
                if k in hints:
                    _check(x, hints[k], source, f"{key}.{k}")
    elif t is dict:
        _want(isinstance(v, dict), source, key, "a mapping of numbers", v)
        for k, x in v.items():
            _check(x, float, source, f"{key}.{k}")
    elif t is tuple:
        _want(isinstance(v, list), source, key, "a list of numbers", v)
        for i, x in enumerate(v):
            _check(x, float, source, f"{key}[{i}]")
    elif t in (int, float):
        number = isinstance(v, int) or (t is float and isinstance(v, float))
        hint = " (YAML reads 2e-4 as text: write 2.0e-4)" if t is float and _numeric_text(v) else ""
        _want(number and not isinstance(v, bool), source, key, ("an integer" if t is int else "a number") + hint, v)
    elif t in (str, bool):
        _want(isinstance(v, t), source, key, t.__name__, v)


def _numeric_text(v) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return isinstance(v, str)


def _want(ok: bool, source: str, key: str, expected: str, got) -> None:
    if not ok:
        shown = repr(got) if not isinstance(got, (dict, list)) else type(got).__name__
        raise UserInputError(f"{source}: {key}: expected {expected}, got {shown}")
