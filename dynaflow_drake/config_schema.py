"""The one schema checker of the YAML files users write: scenarios, Monte Carlo specs, training configs.

`check(value, type, path, source, scalars=...)` raises one UserInputError line,
`<source>: <key path>: expected ..., got ...`, unless the raw YAML data fits the type: a dataclass (a
mapping of its fields; an unknown key is an error; root keys starting with `_` hold YAML anchors), a
tagged variant (a Union of dataclasses, chosen by the `_tag` that pydrake's yaml_load_data gives a
`!Name` tag), a Union of a scalar and one dataclass (e.g. a preset name or a mapping), Optional,
List/Tuple, Dict, Any, and the scalars int, float, str, bool; `typing.Annotated[T, AtLeast(n)]` adds
a bound, checked and named with the type. Value rules that are not types (ranges that depend on other
values, membership in a set of names) stay with each file's loader.

Scalars are judged by what reads the value next (`scalars=`):
- DRAKE: pydrake's yaml_load_typed, which parses a scalar's text as the field's type ('2e-4' is a
  float, 'true' a bool, 2.0 an int); errors use its type names (float, int, str, bool). Scenarios and
  their disturbance entries.
- PLAIN: the value is used as PyYAML typed it (YAML 1.1, where 2e-4 is text), so it must have the type
  already; errors say "a number", "an integer". The Monte Carlo spec's own keys, training configs.
"""

from __future__ import annotations

import dataclasses as dc
import typing

from dynaflow_drake.errors import UserInputError

DRAKE, PLAIN = "drake", "plain"


@dc.dataclass(frozen=True)
class AtLeast:
    """`Annotated[int, AtLeast(1)]`: a number >= 1; `Annotated[List[int], AtLeast(1)]`: a list of >= 1 items."""

    n: int


def hints(cls) -> dict:
    """The resolved field types of a dataclass (with their Annotated bounds)."""
    return typing.get_type_hints(cls, include_extras=True)


def union_options(t) -> tuple:
    """The alternatives of a Union other than a plain Optional (None left out), else ()."""
    if typing.get_origin(t) is typing.Union:
        args = tuple(a for a in typing.get_args(t) if a is not type(None))
        if len(args) > 1 or type(None) not in typing.get_args(t):
            return args
    return ()


def strip_optional(t):
    if typing.get_origin(t) is typing.Union and type(None) in typing.get_args(t):
        args = tuple(a for a in typing.get_args(t) if a is not type(None))
        return args[0] if len(args) == 1 else typing.Union[args]
    return t


def describe(v) -> str:
    """A raw YAML value as an error message shows it."""
    if isinstance(v, dict):
        return f"a tagged mapping !{v['_tag'].lstrip('!')}" if "_tag" in v else "a mapping"
    if isinstance(v, list):
        return "a list" if v else "an empty list"
    return f"{v!r}"


def fail(source: str, path: str, msg: str):
    raise UserInputError(f"{source}: {path or 'top level'}: {msg}")


def check_fields(d: dict, fields: dict, source: str, *, scalars: str) -> None:
    """check() each value of the mapping d whose key has a type in `fields`; other keys are the caller's."""
    for key, v in d.items():
        if key in fields:
            check(v, fields[key], str(key), source, scalars=scalars)


def check(v, t, path: str, source: str, *, scalars: str) -> None:
    """Raise UserInputError naming `source` and `path` unless the raw YAML value v fits the schema type t."""
    if t is typing.Any:
        return
    if typing.get_origin(t) is typing.Union and type(None) in typing.get_args(t):
        if v is None:
            return
        t = strip_optional(t)
    bound = None
    if typing.get_origin(t) is typing.Annotated:
        t, *meta = typing.get_args(t)
        bound = next((m.n for m in meta if isinstance(m, AtLeast)), None)
    options = union_options(t)
    if options and all(dc.is_dataclass(o) for o in options):
        _check_variant(v, options, path, source, scalars)
        return
    if options:  # e.g. a preset name or a mapping of fields; a number or !Uniform {min, max}
        mappings = [o for o in options if dc.is_dataclass(o)]
        lists = [o for o in options if typing.get_origin(o) in (list, tuple)]
        tag = v.get("_tag", "").lstrip("!") if isinstance(v, dict) else None
        # pydrake reads a mapping as the union's dataclass only by its tag, unless that dataclass comes first
        tagged = scalars == DRAKE and mappings and options[0] is not mappings[0]
        if isinstance(v, dict) and len(mappings) == 1 and (tag == mappings[0].__name__ or (not tag and not tagged)):
            check({k: x for k, x in v.items() if k != "_tag"}, mappings[0], path, source, scalars=scalars)
        elif isinstance(v, list) and lists:
            check(v, lists[0], path, source, scalars=scalars)
        elif isinstance(v, dict) or not any(_scalar_ok(v, o, scalars) for o in options if o not in mappings + lists):
            expected = " or ".join(f"!{o.__name__} {{...}}" if o in mappings and tagged else f"a mapping of {o.__name__} fields"
                                   if o in mappings else "a list" if o in lists else _scalar_name(o, scalars) for o in options)
            fail(source, path, f"expected {expected}, got {describe(v)}")
        return
    if dc.is_dataclass(t):
        _check_fields_of(v, t, path, source, scalars)
        return
    origin = typing.get_origin(t)
    if origin in (list, tuple):
        if not isinstance(v, list) or len(v) < (bound or 0):
            what = "a list" if not bound else "a non-empty list" if bound == 1 else f"a list of at least {bound} items"
            fail(source, path, f"expected {what}, got {describe(v)}")
        (item_type, *_) = typing.get_args(t)  # Tuple[float, ...]: the first
        for i, x in enumerate(v):
            check(x, item_type, f"{path}[{i}]", source, scalars=scalars)
        return
    if origin is dict:
        if not isinstance(v, dict) or "_tag" in v:
            fail(source, path, f"expected a mapping, got {describe(v)}")
        _, value_type = typing.get_args(t)
        for key, x in v.items():
            check(x, value_type, f"{path}.{key}", source, scalars=scalars)
        return
    ok = _scalar_ok(v, t, scalars) and (bound is None or float(v) >= bound)
    if not ok:
        name = _scalar_name(t, scalars) + ("" if bound is None else f" >= {bound}")
        hint = " (YAML reads 2e-4 as text: write 2.0e-4)" if scalars == PLAIN and t is float and _parses(float, v) else ""
        fail(source, path, f"expected {name}{hint}, got {describe(v)}")


def _check_variant(v, options: tuple, path: str, source: str, scalars: str) -> None:
    tag = v.get("_tag") if isinstance(v, dict) else None
    names = [o.__name__ for o in options]
    if tag is None:
        if not isinstance(v, dict):
            fail(source, path, f"expected one of !{', !'.join(names)} {{...}}, got {describe(v)}")
        chosen = options[0]
    else:
        matches = [o for o in options if o.__name__ == tag.lstrip("!")]
        if not matches:
            fail(source, path, f"unknown tag {tag} (expected one of !{', !'.join(names)})")
        chosen = matches[0]
    check({k: x for k, x in v.items() if k != "_tag"}, chosen, path, source, scalars=scalars)


def _check_fields_of(v, t, path: str, source: str, scalars: str) -> None:
    if not isinstance(v, dict):
        fail(source, path, f"expected a mapping of {t.__name__} fields, got {describe(v)}")
    if "_tag" in v:
        fail(source, path, f"unexpected tag {v['_tag']} (this field is a plain {t.__name__} mapping)")
    fields = hints(t)
    for key, x in v.items():
        sub = f"{path}.{key}" if path else str(key)
        if path == "" and str(key).startswith("_"):
            continue  # root-level private keys hold YAML anchors (Drake's convention)
        if key not in fields:
            known = ", ".join(sorted(fields)) or "none"
            fail(source, sub, f"unknown key (expected one of: {known})")
        check(x, fields[key], sub, source, scalars=scalars)


def _scalar_ok(v, t, scalars: str) -> bool:
    number = not isinstance(v, bool)
    if scalars == DRAKE:  # the text of a scalar is parsed as t
        if t is bool:
            return isinstance(v, bool) or v in ("true", "false")
        if t is int:
            return number and (isinstance(v, int) or (isinstance(v, float) and v.is_integer()) or _parses(int, v))
        if t is float:
            return number and (isinstance(v, (int, float)) or _parses(float, v))
    elif t in (int, float):
        return number and isinstance(v, int if t is int else (int, float))
    return t in (str, bool) and isinstance(v, t)


def _scalar_name(t, scalars: str) -> str:
    if scalars == PLAIN and t in (int, float):
        return "an integer" if t is int else "a number"
    return t.__name__


def _parses(kind, v) -> bool:
    """A text that `kind` reads."""
    if not isinstance(v, str):
        return False
    try:
        kind(v)
    except ValueError:
        return False
    return True
