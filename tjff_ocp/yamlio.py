"""YAML input with line-accurate, one-line error messages.

A YAML file is parsed into plain Python data while remembering the line of every key, then
validated against a pydantic model whose unknown keys are errors. Any problem raises
:class:`~tjff_ocp.errors.SpecError` (or the subclass given) as ``file:line: key.path: message``.

Parsing is bounded (every YAML reader of the project goes through :func:`load_yaml` or
:func:`parse_yaml_text`): a file larger than :data:`MAX_YAML_BYTES`, binary data, nesting deeper than
:data:`MAX_DEPTH`, an alias that refers to itself, aliases that expand past :data:`MAX_NODES` nodes
(a "billion laughs" bomb) and every explicit tag (``!!python/name``, ``!custom``, even ``!!str``)
are refused in one line. Plain files never need tags or deep nesting.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from tjff_ocp.errors import InputFileError, SpecError

__all__ = ["StrictModel", "check_key_path", "load_yaml", "load_yaml_model", "validate_data", "KeyLines", "read_text_file",
           "parse_yaml_text", "MAX_YAML_BYTES", "MAX_DEPTH", "MAX_NODES"]

#: Largest YAML file read [bytes] (maneuver, vehicle and spec files are a few kB).
MAX_YAML_BYTES = 2_000_000
#: Deepest nesting of mappings/sequences accepted.
MAX_DEPTH = 64
#: Most nodes a document may expand to once aliases are followed (the shipped files have < 2000).
MAX_NODES = 50_000
#: Largest text (CSV) file read by :func:`read_text_file` [bytes].
MAX_TEXT_BYTES = 2_000_000_000


class _Refused(Exception):
    """Raised inside the bounded composer; turned into the caller's InputFileError."""

    def __init__(self, message: str, line: int | None):
        super().__init__(message)
        self.message, self.line = message, line


class _BoundedLoader(yaml.SafeLoader):
    """A safe loader's composer that refuses tags, self-referencing aliases and deep nesting."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0
        self._open: set[str] = set()

    def compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        event = self.peek_event()
        line = event.start_mark.line + 1 if event.start_mark is not None else None
        if isinstance(event, yaml.AliasEvent):
            if event.anchor in self._open:
                raise _Refused(f"recursive alias *{event.anchor} (it refers to the node that contains it)", line)
            return super().compose_node(parent, index)
        tag = getattr(event, "tag", None)
        if tag is not None and tag != "!":
            raise _Refused(f"tags are not allowed (got {tag!r}); write plain values", line)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(f"nesting deeper than {MAX_DEPTH} levels", line)
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            self._open.add(anchor)
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1
            if anchor is not None:
                self._open.discard(anchor)


def read_text_file(path: str | Path, error: type[InputFileError] = SpecError, kind: str = "text",
                   max_bytes: int = MAX_TEXT_BYTES) -> str:
    """Read a user's text file (UTF-8, a BOM allowed), refusing binary data in one line.

    Raises
    ------
    InputFileError
        (of class ``error``) if the file is missing, a folder, larger than ``max_bytes``, holds NUL
        bytes or is not valid UTF-8. The message never echoes the file's contents.
    """
    p = Path(path)
    if p.is_dir():
        raise error(str(p), f"is a folder; expected a {kind} file")
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise error(str(p), f"file too large for a {kind} file ({size} bytes; at most {max_bytes})")
        raw = p.read_bytes()
    except OSError as exc:
        raise error(str(p), f"cannot read file ({exc.strerror})") from None
    nul = raw.find(b"\0", 0, 1 << 20)
    if nul >= 0:
        raise error(str(p), f"not a text file (binary data: NUL byte at offset {nul}); expected a {kind} file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise error(str(p), f"not a text file (invalid UTF-8 at byte {exc.start}); expected a {kind} file",
                    line=line) from None
    return text

T = TypeVar("T", bound=BaseModel)

#: Maps a key path (tuple of str/int) to its 1-based line in the file.
KeyLines = dict[tuple, int]


class StrictModel(BaseModel):
    """Pydantic base for every file schema: unknown keys are errors, objects are frozen, and no
    float field accepts NaN or infinity (``.nan``, ``.inf``): omit a key for "unbounded"."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


def _construct(node: yaml.Node, path: tuple, lines: KeyLines, budget: list[int] | None = None) -> Any:
    if budget is not None:
        budget[0] -= 1
        if budget[0] < 0:
            raise _Refused(f"aliases expand to more than {MAX_NODES} nodes (an alias bomb?)", node.start_mark.line + 1)
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = _scalar(key_node) if isinstance(key_node, yaml.ScalarNode) else str(key_node.value)
            if key in out:
                raise _DuplicateKey(path + (key,), key_node.start_mark.line + 1)
            out[key] = _construct(value_node, path + (key,), lines, budget)
            lines[path + (key,)] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, path + (i,), lines, budget) for i, v in enumerate(node.value)]
    return _scalar(node)


class _DuplicateKey(Exception):
    def __init__(self, path: tuple, line: int):
        self.path, self.line = path, line


def _expanded_size(node: yaml.Node, memo: dict[int, int]) -> int:
    """Number of nodes once every alias is followed (memoized: linear in the file's size)."""
    key = id(node)
    if key in memo:
        return memo[key]
    if isinstance(node, yaml.MappingNode):
        n = 1 + sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in node.value)
    elif isinstance(node, yaml.SequenceNode):
        n = 1 + sum(_expanded_size(v, memo) for v in node.value)
    else:
        n = 1
    memo[key] = n
    return n


_SCALAR_LOADER = yaml.SafeLoader("")


def _scalar(node: yaml.ScalarNode) -> Any:
    """Resolve a scalar with the safe loader's implicit typing (int, float, bool, null, str)."""
    loader = _SCALAR_LOADER  # one loader for every scalar (creating one costs more than the scalar)
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.constructed_objects.clear()
        loader.recursive_objects.clear()


def dotted(path: tuple) -> str:
    """Format a key path as ``phases[1].bounds.z``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


def load_yaml(path: str | Path, error: type[InputFileError] = SpecError) -> tuple[Any, KeyLines]:
    """Parse a YAML file into plain data and a key-path -> line map.

    Raises
    ------
    InputFileError
        (of class ``error``) if the file is missing, not valid YAML, or has a duplicate key.
    """
    path = Path(path)
    text = read_text_file(path, error, kind="YAML", max_bytes=MAX_YAML_BYTES)
    data, lines = parse_yaml_text(text, str(path), error)
    if data is None:
        raise error(str(path), "file is empty; expected a mapping of keys")
    return data, lines


def parse_yaml_text(text: str, where: str = "<text>", error: type[InputFileError] = SpecError
                    ) -> tuple[Any, KeyLines]:
    """Parse YAML text with the bounded loader into plain data and a key-path -> line map.

    An empty document gives ``(None, {})``. Used for files (:func:`load_yaml`) and for the values of
    ``--set key=value`` overrides.

    Raises
    ------
    InputFileError
        (of class ``error``) for invalid YAML, a tag, a recursive alias, an alias bomb, too deep
        nesting or a duplicate key.
    """
    lines: KeyLines = {}
    loader = None
    try:
        loader = _BoundedLoader(text)  # the reader refuses control characters here
        node = loader.get_single_node()
        if node is None:
            return None, lines
        size = _expanded_size(node, {})
        if size > MAX_NODES:
            raise _Refused(f"aliases expand to {size:.3g} nodes, more than {MAX_NODES} (an alias bomb?)",
                           node.start_mark.line + 1)
        data = _construct(node, (), lines, [MAX_NODES])
    except _Refused as exc:
        raise error(where, exc.message, line=exc.line) from None
    except _DuplicateKey as exc:
        raise error(where, "duplicate key", key=dotted(exc.path), line=exc.line) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise error(where, f"not a text file: control character #x{exc.character:04x} at character {exc.position}",
                    line=line) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(where, f"not valid YAML: {' '.join(str(problem).split())}", line=line) from None
    except RecursionError:
        raise error(where, f"nesting too deep (at most {MAX_DEPTH} levels)") from None
    finally:
        if loader is not None:
            loader.dispose()
    return data, lines


def _line_for(loc: tuple, lines: KeyLines) -> int | None:
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def validate_data(data: Any, model: type[T], path: str | Path, lines: KeyLines | None = None,
                  error: type[InputFileError] = SpecError, context: dict | None = None) -> T:
    """Validate already-parsed data against ``model``; raise ``error`` on the first problem."""
    lines = lines or {}
    if not isinstance(data, dict):
        # never echo the content: the "file" may be anything (vehicle: /etc/passwd)
        raise error(str(path), f"expected a mapping of keys (a YAML file of key: value lines); got "
                               f"{'a list' if isinstance(data, list) else 'a single ' + type(data).__name__}",
                    line=lines.get(()))
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        errors = exc.errors()
        # unknown keys first: a misspelt key also shows up as a missing required one
        errors.sort(key=lambda e: e["type"] != "extra_forbidden")
        first = errors[0]
        loc = _data_loc(data, first["loc"])
        msg = first["msg"]
        kind = first["type"]
        if kind == "extra_forbidden":
            msg = "unknown key"
            parent = _allowed_keys(model, loc[:-1])
            if parent:
                msg += f"; expected one of: {', '.join(sorted(parent))}"
        elif kind == "missing":
            msg = "required key is missing"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        elif "input" in first and kind not in ("missing",):
            got = first["input"]
            if not isinstance(got, (dict, list)):
                text = repr(got)
                msg = f"{msg} (got {text if len(text) <= 60 else text[:57] + '...'})"
        raise error(str(path), msg, key=dotted(loc) if loc else None, line=_line_for(loc, lines)) from None


def _data_loc(data: Any, loc: tuple) -> tuple:
    """The part of a pydantic error location that exists in the data (drops union-member and
    validator tags such as ``float`` or ``function-after[...]``); a missing last key is kept."""
    out: list = []
    cur = data
    parts = [p for p in loc if not (isinstance(p, str) and p.startswith("function-"))]
    for i, part in enumerate(parts):
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
            out.append(part)
        elif isinstance(cur, list) and isinstance(part, int) and -len(cur) <= part < len(cur):
            cur = cur[part]
            out.append(part)
        elif isinstance(cur, dict) and i == len(parts) - 1:
            out.append(part)  # a missing required key
        elif isinstance(cur, dict) and isinstance(part, str) and not any(isinstance(q, int) for q in parts[i:]) \
                and part not in ("float", "int", "str", "bool") and not part.startswith(("list[", "dict[", "tuple[")):
            out.append(part)
            cur = None
    return tuple(out)


def _allowed_keys(model: type[BaseModel], loc: tuple) -> list[str]:
    """Field names of the (nested) model at ``loc``, best effort, for the unknown-key hint."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            return []
        ann = fields[part].annotation
        current = _inner_model(ann)
        if current is None:
            return []
    fields = getattr(current, "model_fields", None)
    return list(fields) if fields else []


def _inner_model(ann: Any) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def load_yaml_model(path: str | Path, model: type[T], error: type[InputFileError] = SpecError,
                    context: dict | None = None) -> T:
    """Load and validate a YAML file in one step.

    Parameters
    ----------
    path
        The YAML file.
    model
        A pydantic model (subclass of :class:`StrictModel` so unknown keys are errors).
    error
        The :class:`InputFileError` subclass to raise.
    context
        Passed to pydantic validators (e.g. ``{"base_dir": ...}``).

    Returns
    -------
    An instance of ``model``.
    """
    data, lines = load_yaml(path, error)
    return validate_data(data, model, path, lines, error, context)


def _field_paths(model: Any, prefix: str = "", depth: int = 0) -> list[str]:
    """Every dotted key path a schema accepts (lists as ``[0]``), for the nearest-path hint."""
    out: list[str] = []
    fields = getattr(model, "model_fields", None)
    if not fields or depth > 6:
        return out
    for name, info in fields.items():
        path = f"{prefix}.{name}" if prefix else name
        out.append(path)
        inner = _inner_model(info.annotation)
        if inner is not None:
            sub = f"{path}[0]" if _is_list(info.annotation) else path
            out += _field_paths(inner, sub, depth + 1)
    return out


def _is_list(ann: Any) -> bool:
    origin = getattr(ann, "__origin__", None)
    if origin in (list, tuple):
        return True
    return any(_is_list(a) for a in getattr(ann, "__args__", ()) or () if a is not type(None))


def _is_free_dict(ann: Any) -> bool:
    """Whether the annotation is a ``dict[str, ...]`` of free keys (solver options, weights)."""
    if getattr(ann, "__origin__", None) is dict:
        return True
    return any(_is_free_dict(a) for a in getattr(ann, "__args__", ()) or ())


def check_key_path(model: type[BaseModel], parts: list, where: str, text: str,
                   error: type[InputFileError] = SpecError) -> None:
    """Check that a ``--set`` key path exists in the schema ``model``; name the nearest valid path.

    ``parts`` are the path's keys (str) and list indices or item names (int or str after a list).

    Raises
    ------
    InputFileError
        (of class ``error``) naming the first part that does not exist and the nearest valid path.
    """
    import difflib

    current: Any = model
    in_list = False
    canon = ""
    for i, part in enumerate(parts):
        if in_list:  # an index or an item name
            in_list = False
            canon += "[0]"
            continue
        fields = getattr(current, "model_fields", None)
        if fields is None:
            return  # a free mapping or a value: the schema validation judges the rest
        if not isinstance(part, str) or part not in fields:
            so_far = dotted(tuple(parts[:i])) if i else ""
            valid = _field_paths(model)
            wanted = f"{canon}.{part}" if canon else str(part)
            close = difflib.get_close_matches(wanted, valid, n=1, cutoff=0.6)
            if close and canon and close[0].startswith(canon + "."):  # in the user's own spelling
                close = [f"{so_far}.{close[0][len(canon) + 1:]}"]
            hint = f"; nearest valid path: {close[0]}" if close else f"; valid keys here: {', '.join(fields)}"
            raise error(where, f"--set {text}: no key {part!r} in {so_far or 'the file'}{hint}",
                        key=dotted(tuple(parts[:i + 1])))
        canon = f"{canon}.{part}" if canon else part
        ann = fields[part].annotation
        if _is_free_dict(ann) and _inner_model(ann) is None:
            return
        inner = _inner_model(ann)
        in_list = _is_list(ann)
        if inner is None:
            if i < len(parts) - 1 and not in_list:
                raise error(where, f"--set {text}: {dotted(tuple(parts[:i + 1]))} is a value, it has no sub-keys",
                            key=dotted(tuple(parts[:i + 2])))
            return
        current = inner
