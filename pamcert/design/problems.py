"""Problems of a design file → one :class:`~pamcert.errors.DesignFileError`.

A *problem* is a ``(key path, message)`` pair, e.g. ``("plant.N", "expected a positive integer
such as 8, got 8.5")``. :func:`error_problems` turns a pydantic ``ValidationError`` into problems
with pamcert's messages (what a missing key expects, which keys are allowed next to an unknown
one); :func:`problems_to_error` lists them all, in file order, in one error whose ``key`` and
``line`` are those of the first.
"""

from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, get_args, get_origin

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from pamcert.design.fields import Expect
from pamcert.design.types import Source
from pamcert.design.units import describe_value
from pamcert.errors import DesignFileError

__all__ = [
    "MAX_PROBLEMS_LISTED",
    "Problem",
    "error_problems",
    "problems_to_error",
    "validation_error_to_design_error",
]

#: A problem of a design file: (dotted key path, message).
Problem = tuple[str, str]

#: Most problems listed in one error message (the count says how many there are).
MAX_PROBLEMS_LISTED = 50


def problems_to_error(
    problems: Iterable[Problem],
    *,
    path: str | None,
    key_lines: Mapping[str, int] | None = None,
) -> DesignFileError:
    """One DesignFileError listing every ``(key, message)`` problem, in file order.

    With one problem the message is that problem's; with several it is ``"N problems:"``
    followed by one ``key.path: message (line L)`` line each (at most
    :data:`MAX_PROBLEMS_LISTED`). ``key`` and ``line`` of the error are those of the first
    problem in the file. A problem given twice is listed once.

    Parameters
    ----------
    problems : iterable of (str, str)
        ``(key path, message)`` pairs; at least one.
    path : str or None
        The design file.
    key_lines : mapping, optional
        Key → line (:func:`pamcert.design.keylines.scan_key_lines`); a key without a line
        takes that of its nearest parent table.

    Returns
    -------
    pamcert.errors.DesignFileError

    Examples
    --------
    >>> e = problems_to_error([("plant.N", "expected a positive integer such as 8, got 8.5")],
    ...                       path="d.toml", key_lines={"plant.N": 9})
    >>> str(e)
    'd.toml:9: plant.N: expected a positive integer such as 8, got 8.5'
    """
    lines_of = Source(path="", sha256="", key_lines=dict(key_lines or {})).line_of
    seen: set[tuple[str, str]] = set()
    items: list[tuple[float, int, str, str, int | None]] = []
    for order, (key, msg) in enumerate(problems):
        if (key, msg) in seen:
            continue
        seen.add((key, msg))
        line = lines_of(key)
        items.append((line if line is not None else math.inf, order, key, msg, line))
    if not items:
        raise ValueError("problems_to_error needs at least one problem")
    items.sort()
    _, _, key0, msg0, line0 = items[0]
    if len(items) == 1:
        return DesignFileError(msg0, path=path, key=key0 or None, line=line0)
    lines = [f"{len(items)} problems:"]
    for _, _, key, msg, line in items[:MAX_PROBLEMS_LISTED]:
        where = f" (line {line})" if line is not None else ""
        lines.append(f"  {key or '<file>'}: {msg}{where}")
    if len(items) > MAX_PROBLEMS_LISTED:
        lines.append(f"  ... and {len(items) - MAX_PROBLEMS_LISTED} more")
    return DesignFileError("\n".join(lines), path=path, key=key0 or None, line=line0)


@functools.cache
def _model_fields_by_alias(model: type[BaseModel]) -> dict[str, FieldInfo]:
    return {(f.alias or name): f for name, f in model.model_fields.items()}


def _submodel(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _lists_tables(annotation: Any) -> bool:
    """True if ``annotation`` (or a member of its union) is a list of tables."""
    for a in (annotation, *get_args(annotation)):
        if get_origin(a) is list:
            item = (get_args(a) or (None,))[0]
            item = get_origin(item) or item
            return isinstance(item, type) and issubclass(item, (dict, BaseModel))
    return False


def _walk(
    model: type[BaseModel] | None, loc: Sequence[Any]
) -> tuple[FieldInfo | None, type[BaseModel] | None]:
    """(FieldInfo at ``loc``, model that holds it) by walking nested models; Nones if unknown."""
    field, holder = None, None
    current = model
    for part in loc:
        if current is None:
            return None, None
        fields = _model_fields_by_alias(current)
        if part not in fields:
            return None, None
        field, holder = fields[part], current
        current = _submodel(field.annotation)
    return field, holder


def _expect_of(field: FieldInfo | None) -> str | None:
    for meta in getattr(field, "metadata", ()) or ():
        if isinstance(meta, Expect):
            return meta.text
    return None


def _message(
    err: Mapping[str, Any], model: type[BaseModel] | None, key: str, hint: bool = True
) -> str:
    etype = err.get("type", "")
    loc = tuple(err.get("loc", ()))
    value = err.get("input")
    if etype == "pamcert":
        return str(err.get("ctx", {}).get("detail", err.get("msg", "")))
    if etype == "missing":
        field, _ = _walk(model, loc)
        if field is not None and _submodel(field.annotation) is not None:
            return f"missing required table [{key}]"
        expect = _expect_of(field)
        return "missing required key" + (f"; expected {expect}" if expect else "")
    if etype == "extra_forbidden":
        parent_field, _ = _walk(model, loc[:-1]) if loc[:-1] else (None, None)
        parent = _submodel(parent_field.annotation) if parent_field is not None else None
        if not loc[:-1]:
            parent = model
        allowed = sorted(_model_fields_by_alias(parent)) if parent is not None else []
        name = str(loc[-1]) if loc else ""
        close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6) if hint else []
        msg = "unknown key"
        if close:
            msg += f' (did you mean "{close[0]}"?)'
        if allowed:
            msg += "; allowed here: " + ", ".join(allowed)
        return msg
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        field, _ = _walk(model, loc)
        if field is not None and _submodel(field.annotation) is not None:
            return f"expected a table [{key}], got {describe_value(value)}"
        return f"expected a table, got {describe_value(value)}"
    if etype == "list_type":
        field, _ = _walk(model, loc)
        if field is not None and _lists_tables(field.annotation):
            return f"expected an array of tables [[{key}]], got {describe_value(value)}"
        return f"expected {_expect_of(field) or 'an array [...]'}, got {describe_value(value)}"
    msg = str(err.get("msg", "invalid value"))
    msg = msg[:1].lower() + msg[1:]
    return f"{msg}, got {describe_value(value)}"


def validation_error_to_design_error(
    err: ValidationError,
    *,
    path: str | None,
    key_prefix: str | Sequence[str | int] = "",
    key_lines: Mapping[str, int] | None = None,
    model: type[BaseModel] | None = None,
) -> DesignFileError:
    """Convert a pydantic ``ValidationError`` into one DesignFileError (see problems_to_error).

    Parameters
    ----------
    err : pydantic.ValidationError
        The error of validating ``model``.
    path : str or None
        The design file.
    key_prefix : str or sequence
        Prepended to every error location, e.g. ``"scenario.1"`` gives keys such as
        ``"scenario.1.reference.value"``.
    key_lines : mapping, optional
        Key → line, to give lines and order problems by position in the file.
    model : pydantic model class, optional
        The model that was validated; used to say what a missing key expects and which keys
        are allowed next to an unknown one.
    """
    return problems_to_error(
        error_problems(err, key_prefix=key_prefix, model=model), path=path, key_lines=key_lines
    )


def error_problems(
    err: ValidationError,
    *,
    key_prefix: str | Sequence[str | int] = "",
    model: type[BaseModel] | None = None,
) -> list[Problem]:
    """The ``(key, message)`` problems of a pydantic ``ValidationError``.

    Parameters
    ----------
    err : pydantic.ValidationError
        The error of validating ``model``.
    key_prefix : str or sequence
        Prepended to every error location (see :func:`validation_error_to_design_error`).
    model : pydantic model class, optional
        The model that was validated, for the messages of missing and unknown keys.

    Returns
    -------
    list of (str, str)
        One problem per pydantic error, in pydantic's order. A message raised with
        :func:`pamcert.design.fields.invalid_value` is kept verbatim, at its sub-key.
    """
    if isinstance(key_prefix, str):
        prefix = [p for p in key_prefix.split(".") if p]
    else:
        prefix = [str(p) for p in key_prefix]
    out = []
    for i, e in enumerate(err.errors(include_url=False)):
        loc = [str(p) for p in e.get("loc", ())]
        sub = e.get("ctx", {}).get("subkey", "") if e.get("type") == "pamcert" else ""
        parts = prefix + loc + ([p for p in str(sub).split(".") if p] if sub else [])
        key = ".".join(parts)
        out.append((key, _message(e, model, key, hint=i < MAX_PROBLEMS_LISTED)))
    return out
