"""The one schema checker of the YAML files users write: scenarios, Monte Carlo specs, training configs.

`check(value, type, path, source, scalars=...)` raises one UserInputError line,
`<source>: <key path>: expected ..., got ...`, unless the raw YAML data fits the type: a dataclass (a
mapping of its fields; an unknown key is an error; root keys starting with `_` hold YAML anchors), a
tagged variant (a Union of dataclasses, chosen by the `_tag` that pydrake's yaml_load_data gives a
`!Name` tag), a Union of a scalar and one dataclass (e.g. a preset name or a mapping), Optional,
List/Tuple, Dict, Any, and the scalars int, float, str, bool; `typing.Annotated[T, AtLeast(n)]` adds
a bound, checked and named with the type.

Value rules are declared beside each field, in its type: every number must be finite, and
`Annotated[float, Range(0, 1000, "N")]` bounds it (`Components(...)`: a list of named numbers, each in its
range, e.g. a velocity command). `check` applies them to the raw YAML value, `violation` to a built object
(a dataclass instance made in code, e.g. a sweep point), so one declaration serves both. Rules that relate
several values (a start time before the scenario's end, d_model divisible by num_heads) stay with each
file's loader. Values and keys are quoted at most MAX_QUOTE characters long.

Scalars are judged by what reads the value next (`scalars=`):
- DRAKE: pydrake's yaml_load_typed, which parses a scalar's text as the field's type ('2e-4' is a
  float, 'true' a bool, 2.0 an int); errors use its type names (float, int, str, bool). Scenarios and
  their disturbance entries.
- PLAIN: the value is used as PyYAML typed it (YAML 1.1, where 2e-4 is text), so it must have the type
  already; errors say "a number", "an integer". The Monte Carlo spec's own keys, training configs.
"""

from __future__ import annotations

import dataclasses as dc
import math
import typing

from dynaflow_drake.errors import UserInputError

DRAKE, PLAIN = "drake", "plain"
MAX_QUOTE = 80  # characters of a value or key an error message quotes


@dc.dataclass(frozen=True)
class AtLeast:
    """`Annotated[int, AtLeast(1)]`: a number >= 1; `Annotated[List[int], AtLeast(1)]`: a list of >= 1 items."""

    n: int


@dc.dataclass(frozen=True)
class Range:
    """`Annotated[float, Range(0, 1000, "N")]`: a number in [lo, hi]; `open` "lo", "hi" or "both" excludes those ends."""

    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    open: str = ""

    def holds(self, x: float) -> bool:
        lo_open, hi_open = self.open in ("lo", "both"), self.open in ("hi", "both")
        return (x > self.lo if lo_open else x >= self.lo) and (x < self.hi if hi_open else x <= self.hi)

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        lo_open, hi_open = self.open in ("lo", "both"), self.open in ("hi", "both")
        lo, hi = _text(self.lo), _text(self.hi)
        if self.hi == math.inf:
            return f"{'>' if lo_open else '>='} {lo}{unit}"
        if self.lo == -math.inf:
            return f"{'<' if hi_open else '<='} {hi}{unit}"
        return f"in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}{unit}"


def _text(x: float) -> str:
    return str(int(x)) if math.isfinite(x) and float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


@dc.dataclass(frozen=True)
class Components:
    """`Annotated[List[float], Components(("v_x", Range(...)), ...)]`: exactly these named numbers, each in its range;
    `what` says where the ranges come from (e.g. "the Go1's command envelope")."""

    parts: tuple
    what: str = ""

    def __str__(self) -> str:
        return "[" + ", ".join(name for name, _ in self.parts) + "]"


POSITIVE = Range(0.0, open="lo")
NON_NEGATIVE = Range(0.0)
PROBABILITY = Range(0.0, 1.0)
SEED = Range(0, 2**32 - 1)  # what every seed consumer (numpy, JAX's PRNGKey) takes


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


def quote(text: str) -> str:
    """text, cut to MAX_QUOTE characters (saying how long it was) if it is longer."""
    text = str(text)
    return text if len(text) <= MAX_QUOTE else f"{text[:MAX_QUOTE]}... ({len(text):,} characters)"


def describe(v) -> str:
    """A raw YAML value as an error message shows it (at most MAX_QUOTE characters of it)."""
    if isinstance(v, dict):
        return f"a tagged mapping !{quote(v['_tag'].lstrip('!'))}" if "_tag" in v else "a mapping"
    if isinstance(v, list):
        if v and len(v) <= 12 and all(_is_number(x) for x in v):
            return quote(repr(v))
        return "a list" if v else "an empty list"
    return quote(repr(v))


def fail(source: str, path: str, msg: str):
    raise UserInputError(f"{source}: {path or 'top level'}: {msg}")


def unwrap(t) -> tuple:
    """(t without Optional and Annotated, the value rules and bounds it carried)."""
    meta = []
    while True:
        if typing.get_origin(t) is typing.Union and type(None) in typing.get_args(t):
            t = strip_optional(t)
        elif typing.get_origin(t) is typing.Annotated:
            t, *more = typing.get_args(t)
            meta += more
        else:
            return t, meta


def rule_problem(x, meta) -> str | None:
    """What a number breaks (finiteness, or a Range in meta), as the error's "expected ..." text, else None."""
    try:
        f = float(x)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        return "a finite number"
    for rule in meta:
        if isinstance(rule, Range) and not rule.holds(f):
            return f"a number {rule}"
    return None


def violation(obj, path: str = "") -> tuple[str, str, object] | None:
    """The first value of a built config object (dataclass instance) that breaks its field's rules:
    (key path, expected, got), else None. The objects' counterpart of check()'s rules on raw YAML."""
    types = hints(type(obj))
    for f in dc.fields(obj):
        bad = _value_violation(getattr(obj, f.name), types[f.name], f"{path}.{f.name}" if path else f.name)
        if bad:
            return bad
    return None


def _value_violation(v, t, path: str):
    t, meta = unwrap(t)
    if v is None:
        return None
    if dc.is_dataclass(v):
        return violation(v, path)
    if isinstance(v, (list, tuple)):
        args = typing.get_args(t)
        bad = next(filter(None, (_value_violation(x, args[0] if args else typing.Any, f"{path}[{i}]")
                                 for i, x in enumerate(v))), None)
        for rule in meta:
            if not bad and isinstance(rule, Components) and (part := _components_problem(v, rule)):
                bad = (path, part[1], v) if part[0] is None else (f"{path}[{part[0]}]", part[1], v[part[0]])
        return bad
    if isinstance(v, dict):
        args = typing.get_args(t)
        return next(filter(None, (_value_violation(x, args[1] if args else typing.Any, f"{path}.{quote(k)}")
                                  for k, x in v.items())), None)
    if _is_number(v):
        problem = rule_problem(v, meta)
        return (path, problem, v) if problem else None
    return None


def _components_problem(v: list, rule: Components) -> tuple[int | None, str] | None:
    """(index or None for the length, expected text) of the first part of v that breaks the Components rule."""
    where = f" ({rule.what})" if rule.what else ""
    if len(v) != len(rule.parts):
        return None, f"{len(rule.parts)} values {rule}"
    for i, (x, (name, r)) in enumerate(zip(v, rule.parts)):
        if _is_number(x) and rule_problem(x, [r]):
            return i, f"{name} {r}{where}"
    return None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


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
    t, meta = unwrap(t)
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
        for rule in meta:
            bad = _components_problem([_number(x) for x in v], rule) if isinstance(rule, Components) else None
            if bad:
                where, x = (path, describe(v)) if bad[0] is None else (f"{path}[{bad[0]}]", describe(v[bad[0]]))
                fail(source, where, f"expected {bad[1]}, got {x}")
        return
    if origin is dict:
        if not isinstance(v, dict) or "_tag" in v:
            fail(source, path, f"expected a mapping, got {describe(v)}")
        _, value_type = typing.get_args(t)
        for key, x in v.items():
            check(x, value_type, f"{path}.{quote(key)}", source, scalars=scalars)
        return
    ok = _scalar_ok(v, t, scalars) and (bound is None or float(v) >= bound)
    if not ok:
        name = _scalar_name(t, scalars) + ("" if bound is None else f" >= {bound}")
        hint = " (YAML reads 2e-4 as text: write 2.0e-4)" if scalars == PLAIN and t is float and _parses(float, v) else ""
        fail(source, path, f"expected {name}{hint}, got {describe(v)}")
    if t in (int, float):
        problem = rule_problem(_number(v), meta)
        if problem:
            fail(source, path, f"expected {problem}, got {describe(v)}")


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
        sub = f"{path}.{quote(key)}" if path else quote(key)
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


def _number(v):
    """A raw scalar as a number (DRAKE scalars may be text that parses), else v itself."""
    if isinstance(v, str) and _parses(float, v):
        return float(v)
    return v


def _parses(kind, v) -> bool:
    """A text that `kind` reads."""
    if not isinstance(v, str):
        return False
    try:
        kind(v)
    except ValueError:
        return False
    return True
