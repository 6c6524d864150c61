"""YAML written by a user: read with bounds, checked before any loader sees it, errors as one line.

`read_text` reads at most MAX_BYTES and decodes strict UTF-8; `check_text` walks the parser's event
stream (iterative, so deep nesting cannot overflow the stack) and rejects nesting deeper than
MAX_DEPTH, more than MAX_NODES nodes once aliases are expanded, and duplicate mapping keys. A text
that passes can be handed to any YAML loader (ours: `load`; the scenario's: pydrake's).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from dynaflow_drake.errors import UserInputError

MAX_BYTES = 1 << 20  # 1 MiB: far above any real file; pydrake's pure-Python loader takes ~8 s per MiB
MAX_DEPTH = 32  # nested mappings/lists; real files use fewer than 6
MAX_NODES = 1_000_000  # after alias expansion (a "billion laughs" file stays within MAX_BYTES)
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_text(path: Path, what: str) -> str:
    """The text of the file `path` (a `what`, e.g. "scenario file"), bounded in size and strictly UTF-8."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise UserInputError(f"{path}: cannot read the {what} ({e.strerror})") from None
    if len(data) > MAX_BYTES:
        raise UserInputError(f"{path}: the {what} is larger than the {MAX_BYTES // 2**20} MiB limit")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        bad = f"byte 0x{data[e.start]:02x} at offset {e.start}"
        raise UserInputError(f"{path}: the {what} is not UTF-8 text ({bad})") from None


def check_text(text: str, source: str) -> None:
    """Raise UserInputError naming `source` (and the line) for text no loader should be handed."""
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError as e:  # e.g. undecodable command-line bytes, kept as surrogates
        raise UserInputError(f"{source}: not UTF-8 text (at character {e.start})") from None
    if size > MAX_BYTES:
        raise UserInputError(f"{source}: larger than the {MAX_BYTES // 2**20} MiB limit")
    stack = []  # per open collection: [keys seen (None for a list), next node is a key, `seen` before it, anchor]
    sizes: dict[str, int] = {}  # anchor -> nodes in its (complete) value
    seen = 0  # nodes so far, aliases expanded
    try:
        for event in yaml.parse(text, Loader=_Loader):
            if isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent, yaml.CollectionStartEvent)):
                _check_key(event, stack, source)
            if isinstance(event, yaml.CollectionStartEvent):
                if len(stack) >= MAX_DEPTH:
                    _fail(source, event, f"nested deeper than {MAX_DEPTH} levels")
                stack.append([set() if isinstance(event, yaml.MappingStartEvent) else None, True, seen, event.anchor])
                seen += 1
            elif isinstance(event, yaml.CollectionEndEvent):
                _, _, start, anchor = stack.pop()
                if anchor is not None:
                    sizes[anchor] = seen - start
            elif isinstance(event, yaml.ScalarEvent):
                seen += 1
                if event.anchor is not None:
                    sizes[event.anchor] = 1
            elif isinstance(event, yaml.AliasEvent):
                if event.anchor not in sizes:
                    _fail(source, event, f"alias *{event.anchor} comes before its anchor's value is complete")
                seen += sizes[event.anchor]
            if seen > MAX_NODES:
                _fail(source, event, f"more than {MAX_NODES:,} values once aliases are expanded")
    except yaml.reader.ReaderError as e:  # yaml gives the character's offset, not its line
        line = text.count("\n", 0, e.position) + 1
        raise UserInputError(f"{source}: line {line}: character #x{e.character:04x} is not allowed in YAML "
                             f"({e.reason})") from None
    except yaml.YAMLError as e:
        raise yaml_error(source, e) from None


def load(text: str, source: str):
    """The YAML data of a checked text (plain YAML: tags are errors)."""
    check_text(text, source)
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as e:
        raise yaml_error(source, e) from None


def yaml_error(source: str, e: yaml.YAMLError, hint: str = "") -> UserInputError:
    """One line for a YAML error: the source, the line and column where yaml gives them, the problem."""
    mark = getattr(e, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = getattr(e, "problem", None) or (str(e).splitlines() or [type(e).__name__])[0]
    context = getattr(e, "context", None)
    if context and getattr(e, "problem", None):
        problem = f"{context}, {problem}"
    return UserInputError(f"{source}: invalid YAML{where}: {hint}{problem}")


def _check_key(event, stack: list, source: str) -> None:
    if not stack or stack[-1][0] is None:
        return
    frame = stack[-1]
    is_key, frame[1] = frame[1], not frame[1]
    if is_key and isinstance(event, yaml.ScalarEvent):  # a repeated `<<` too: yaml keeps only the last merge
        if event.value in frame[0]:
            _fail(source, event, f"duplicate key {event.value!r}")
        frame[0].add(event.value)


def _fail(source: str, event, problem: str):
    raise UserInputError(f"{source}: line {event.start_mark.line + 1}: {problem}")
