"""YAML input with line-accurate, one-line error messages.

A YAML file is parsed into plain Python data while remembering the line of every key, then
validated against a pydantic model whose unknown keys are errors. Any problem raises
:class:`~tjff_ocp.errors.SpecError` (or the subclass given) as ``file:line: key.path: message``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from tjff_ocp.errors import InputFileError, SpecError

__all__ = ["StrictModel", "load_yaml", "load_yaml_model", "validate_data", "KeyLines"]

T = TypeVar("T", bound=BaseModel)

#: Maps a key path (tuple of str/int) to its 1-based line in the file.
KeyLines = dict[tuple, int]


class StrictModel(BaseModel):
    """Pydantic base for every file schema: unknown keys are errors, objects are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def _construct(node: yaml.Node, path: tuple, lines: KeyLines) -> Any:
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = _scalar(key_node) if isinstance(key_node, yaml.ScalarNode) else str(key_node.value)
            if key in out:
                raise _DuplicateKey(path + (key,), key_node.start_mark.line + 1)
            out[key] = _construct(value_node, path + (key,), lines)
            lines[path + (key,)] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, path + (i,), lines) for i, v in enumerate(node.value)]
    return _scalar(node)


class _DuplicateKey(Exception):
    def __init__(self, path: tuple, line: int):
        self.path, self.line = path, line


def _scalar(node: yaml.ScalarNode) -> Any:
    """Resolve a scalar with the safe loader's implicit typing (int, float, bool, null, str)."""
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.dispose()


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
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(str(path), f"cannot read file ({exc.strerror})") from None
    lines: KeyLines = {}
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(str(path), f"not valid YAML: {problem}", line=line) from None
    if node is None:
        raise error(str(path), "file is empty; expected a mapping of keys")
    try:
        data = _construct(node, (), lines)
    except _DuplicateKey as exc:
        raise error(str(path), "duplicate key", key=dotted(exc.path), line=exc.line) from None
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
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        errors = exc.errors()
        # unknown keys first: a misspelt key also shows up as a missing required one
        errors.sort(key=lambda e: e["type"] != "extra_forbidden")
        first = errors[0]
        loc = tuple(p for p in first["loc"] if not (isinstance(p, str) and p.startswith("function-")))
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
                msg = f"{msg} (got {got!r})"
        raise error(str(path), msg, key=dotted(loc), line=_line_for(loc, lines)) from None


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
