"""Request bodies of the web API: one field table per endpoint, one check, one error shape.

Every body is checked in three steps, each naming the field as the client wrote it:

1. **Shape** (:func:`parse_body`): the body is a JSON object (UTF-8, at most the size the
   endpoint allows); every key is a field of the endpoint (an unknown key is refused with
   the nearest valid name); every value has its field's kind — a number (JSON ``NaN`` and
   ``Infinity``, which Python's JSON reader accepts, are numbers and fail the range check), a
   whole number, one of a list of names, ``true``/``false``, a text of bounded length or a
   list of numbers of bounded length — and, for a number with a range, lies in that range
   (the range of :mod:`headingctl.ranges` the library itself checks, so the message is
   the one the command line prints). ``null`` means "not given" (the default).
2. **Rules** between fields (:class:`Excludes`, :class:`Needs`, :class:`OneOf`): the
   command line's, so that no field the client gave is silently ignored.
3. **The library's records** (:func:`library_errors`): the scenario, the controller, the
   design spec … check everything that depends on several fields (a step of at most a tenth
   of the run, a sample rate of at most one per step …) and raise
   :class:`~headingctl.errors.ParameterError` naming their field; it is mapped to the
   API's field.

Any failure is an :class:`ApiError`: status 422 and a ``detail`` list of items
``{"loc": ["body", FIELD], "field": FIELD, "value": VALUE, "allowed": TEXT, "msg": LINE,
"type": KIND}`` (FastAPI's shape, plus the field, the value and the range), ``msg`` being
the one line the command line would print for the same value.
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from ..errors import HeadingctlError, ParameterError
from ..ranges import Range, RangeError, show

__all__ = [
    "ApiError",
    "Excludes",
    "Field",
    "Needs",
    "OneOf",
    "item",
    "json_schema",
    "library_errors",
    "parse_body",
    "safe_value",
]

#: Longest text of a value echoed back in an error (a 100 kB string is cut).
_ECHO = 200


def safe_value(value: Any) -> Any:
    """``value`` as it can be echoed in a JSON error: non-finite numbers and long texts as text."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value) if abs(int(value)) < 2**53 else show(value)
    if isinstance(value, numbers.Real):
        x = float(value)
        return x if math.isfinite(x) else show(x)
    if isinstance(value, str):
        return value if len(value) <= _ECHO else value[:_ECHO] + f"… ({len(value)} characters)"
    if isinstance(value, list | tuple):
        return [safe_value(v) for v in value[:6]] + (["…"] if len(value) > 6 else [])
    if isinstance(value, dict):
        return "{...}"
    return show(value)


def _shown(value: Any) -> str:
    text = show(value)
    return text if len(text) <= _ECHO else text[:_ECHO] + "…"


def item(
    field: str,
    value: Any,
    allowed: str,
    *,
    msg: str | None = None,
    where: str = "body",
    kind: str = "value_error",
    index: int | None = None,
) -> dict[str, Any]:
    """One entry of a 422 ``detail`` list.

    Parameters
    ----------
    field : str
        The field as the client wrote it (``"body"`` for the body as a whole).
    value : object
        The value given.
    allowed : str
        What is allowed.
    msg : str, optional
        The one-line message; default ``FIELD = VALUE: must be ALLOWED``.
    where : {"body", "query"}
    index : int, optional
        The entry of a list field.
    """
    name = field if index is None else f"{field}[{index}]"
    loc: list[Any] = [where] if field == "body" else [where, field]
    if index is not None:
        loc.append(index)
    return {
        "loc": loc,
        "field": field,
        "value": safe_value(value),
        "allowed": allowed,
        "msg": msg if msg is not None else f"{name} = {_shown(value)}: must be {allowed}",
        "type": kind,
    }


class ApiError(Exception):
    """A request the API refuses, with the items of its ``detail`` list.

    Parameters
    ----------
    items : list of dict
        :func:`item` entries.
    status : int
        422 for a bad value; 413, 429, 503 … for the other refusals.
    headers : dict, optional
        E.g. ``Retry-After`` with a 429.
    """

    def __init__(
        self,
        items: list[dict[str, Any]],
        *,
        status: int = 422,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(items[0]["msg"] if items else "refused")
        self.items = items
        self.status = status
        self.headers = headers or {}

    @classmethod
    def one(cls, field: str, value: Any, allowed: str, **kw: Any) -> ApiError:
        status = kw.pop("status", 422)
        headers = kw.pop("headers", None)
        return cls([item(field, value, allowed, **kw)], status=status, headers=headers)


@dataclass(frozen=True, slots=True)
class Field:
    """One field of a request body.

    Attributes
    ----------
    name : str
        The key (the command line's option with underscores).
    kind : {"number", "integer", "choice", "flag", "text", "numbers"}
    doc : str
        What it is, with its unit (shown in /docs).
    range : Range, optional
        Checked at once (the library's range; with ``note`` saying why, where the web API
        allows less than the command line).
    note : str
        Appended to the range's text in the message.
    default : object
        The default, for the docs (``None``: none, or the library's).
    required : bool
    choices : callable, optional
        For ``choice``: the valid names, asked each time (registries may grow).
    max_items : int, optional
        For ``numbers``: at most this many entries (at least one).
    max_length : int, optional
        For ``text``: at most this many characters.
    """

    name: str
    kind: str
    doc: str
    range: Range | None = None
    note: str = ""
    default: Any = None
    required: bool = False
    choices: Callable[[], Sequence[str]] | None = field(default=None, compare=False)
    max_items: int | None = None
    max_length: int | None = None

    def allowed(self) -> str:
        """What the field takes, as a phrase."""
        if self.kind in ("number", "integer"):
            if self.range is None:
                return "a whole number" if self.kind == "integer" else "a finite number"
            text = self.range.describe()
            return f"{text} ({self.note})" if self.note else text
        if self.kind == "choice":
            assert self.choices is not None
            return "one of " + ", ".join(f'"{c}"' for c in self.choices())
        if self.kind == "flag":
            return "true or false"
        if self.kind == "text":
            return f"a text of at most {self.max_length} characters"
        each = self.range.describe() if self.range is not None else "a finite number"
        return f"a list of 1 to {self.max_items} numbers, each {each}"

    def check(self, value: Any) -> tuple[Any, list[dict[str, Any]]]:
        """``value`` as the library takes it (SI for a number with a range), and any errors."""
        k = self.kind
        if k in ("number", "integer"):
            return self._number(value)
        if k == "choice":
            assert self.choices is not None
            if isinstance(value, str) and value in self.choices():
                return value, []
            return value, [item(self.name, value, self.allowed())]
        if k == "flag":
            if isinstance(value, bool):
                return value, []
            return value, [item(self.name, value, self.allowed())]
        if k == "text":
            assert self.max_length is not None
            if isinstance(value, str) and len(value) <= self.max_length:
                return value, []
            return value, [item(self.name, value, self.allowed())]
        assert k == "numbers" and self.max_items is not None
        if not isinstance(value, list) or not 1 <= len(value) <= self.max_items:
            return value, [item(self.name, value, self.allowed())]
        out, errors = [], []
        for i, v in enumerate(value):
            x, bad = self._number(v, index=i)
            out.append(x)
            errors += bad
        return out, errors

    def _number(self, value: Any, *, index: int | None = None) -> tuple[Any, list[dict[str, Any]]]:
        integer = self.kind == "integer"
        ok = isinstance(value, numbers.Integral if integer else numbers.Real) and not isinstance(
            value, bool
        )
        allowed = (
            self.allowed()
            if self.kind != "numbers"
            else (self.range.describe() if self.range is not None else "a finite number")
        )
        if not ok:
            return value, [item(self.name, value, allowed, index=index)]
        if self.range is not None:
            name = self.name if index is None else f"{self.name}[{index}]"
            try:
                return self.range.check_given(name, value, note=self.note), []
            except RangeError as e:
                return value, [item(self.name, value, e.allowed, index=index, msg=str(e))]
        if integer:
            return int(value), []
        try:
            x = float(value)
        except OverflowError:  # an integer beyond the float range
            x = math.inf
        if not math.isfinite(x):
            return value, [item(self.name, value, allowed, index=index)]
        return x, []

    def schema(self) -> dict[str, Any]:
        """The field's JSON Schema (for /docs)."""
        s: dict[str, Any] = {"description": self.doc + "."}
        k = self.kind
        if k in ("number", "integer", "numbers"):
            one: dict[str, Any] = {"type": "integer" if k == "integer" else "number"}
            r = self.range
            if r is not None:
                if r.ge is not None and not r.magnitude:
                    one["minimum"] = r.ge
                if r.gt is not None and not r.magnitude:
                    one["exclusiveMinimum"] = r.gt
                if r.le is not None:
                    one["maximum"] = r.le
                if r.lt is not None:
                    one["exclusiveMaximum"] = r.lt
                s["description"] += f" Allowed: {self.allowed()}."
            if k == "numbers":
                s.update(type="array", items=one, minItems=1, maxItems=self.max_items)
            else:
                s.update(one)
        elif k == "choice":
            assert self.choices is not None
            s.update(type="string", enum=list(self.choices()))
        elif k == "flag":
            s["type"] = "boolean"
        else:
            s.update(type="string", maxLength=self.max_length)
        if self.default is not None:
            s["default"] = self.default
        if not self.required:
            s = {
                "anyOf": [s, {"type": "null"}],
                "description": s["description"],
                **({"default": s["default"]} if "default" in s else {}),
            }
        return s


def json_schema(fields: Sequence[Field], title: str) -> dict[str, Any]:
    """The JSON Schema of a body of ``fields`` (unknown keys refused)."""
    return {
        "title": title,
        "type": "object",
        "additionalProperties": False,
        "properties": {f.name: f.schema() for f in fields},
        "required": [f.name for f in fields if f.required],
    }


def _load_json(raw: bytes) -> Any:
    if not raw.strip():
        raise ApiError.one("body", "", "a JSON object", msg="body: empty; send a JSON object")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ApiError.one(
            "body",
            f"<{len(raw)} bytes>",
            "UTF-8 text",
            msg=f"body: not UTF-8 text (byte {e.start})",
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ApiError.one(
            "body",
            _shown(text),
            "a JSON object",
            msg=f"body: malformed JSON: {e.msg} (line {e.lineno}, column {e.colno})",
        ) from None
    except RecursionError:
        raise ApiError.one(
            "body", "<nested>", "a JSON object", msg="body: malformed JSON: nested too deeply"
        ) from None


def parse_body(raw: bytes, fields: Sequence[Field]) -> dict[str, Any]:
    """Check a body's shape and each field's kind and range (steps 1 of the module docstring).

    Returns
    -------
    dict
        The fields given (not ``null``), as the library takes them: numbers with a
        range in SI (``target_deg`` is still in degrees: its range is in degrees).

    Raises
    ------
    ApiError
        Listing every field that is unknown, missing, of the wrong kind or out of range.
    """
    doc = _load_json(raw)
    table = {f.name: f for f in fields}
    if not isinstance(doc, dict):
        raise ApiError.one("body", doc, "a JSON object with the fields " + ", ".join(table))
    errors: list[dict[str, Any]] = []
    out: dict[str, Any] = {}
    for key, value in doc.items():
        f = table.get(key)
        if f is None:
            close = difflib.get_close_matches(key, list(table), n=1, cutoff=0.6)
            hint = f'; did you mean "{close[0]}"?' if close else ""
            errors.append(
                item(
                    key,
                    value,
                    f"a field of {', '.join(table)}",
                    msg=f"{_shown(key)}: unknown field{hint} (valid: {', '.join(table)})",
                    kind="extra_forbidden",
                )
            )
            continue
        if value is None:
            continue  # null: not given, the default
        x, bad = f.check(value)
        errors += bad
        if not bad:
            out[key] = x
    for f in fields:
        if f.required and f.name not in out and not any(e["field"] == f.name for e in errors):
            errors.append(
                item(f.name, None, f.allowed(), kind="missing", msg=f"{f.name}: missing ({f.doc})")
            )
    if errors:
        raise ApiError(errors)
    return out


# --- rules between fields (the command line's _option_rules) ---------------------------


@dataclass(frozen=True, slots=True)
class Excludes:
    """``option`` contradicts each of ``others``: a body may give it or them, not both."""

    option: str
    others: tuple[str, ...]
    why: str

    def violation(self, given: Mapping[str, Any]) -> list[dict[str, Any]]:
        if self.option in given:
            for o in self.others:
                if o in given:
                    msg = f"{self.option} and {o} cannot be used together: {self.why}"
                    return [
                        item(
                            f, given[f], f"not both {self.option} and {o}", msg=msg, kind="conflict"
                        )
                        for f in (self.option, o)
                    ]
        return []


@dataclass(frozen=True, slots=True)
class OneOf:
    """At most one of ``options`` may be given."""

    options: tuple[str, ...]
    why: str

    def violation(self, given: Mapping[str, Any]) -> list[dict[str, Any]]:
        there = [o for o in self.options if o in given]
        if len(there) <= 1:
            return []
        msg = (
            f"give at most one of {', '.join(self.options)} (given: "
            f"{' and '.join(there)}): {self.why}"
        )
        return [
            item(o, given[o], f"at most one of {', '.join(self.options)}", msg=msg, kind="conflict")
            for o in there
        ]


@dataclass(frozen=True, slots=True)
class Needs:
    """``option`` means something only where ``holds(given)`` (e.g. another field's value)."""

    option: str
    need: str
    why: str
    holds: Callable[[Mapping[str, Any]], bool] = field(compare=False)

    def violation(self, given: Mapping[str, Any]) -> list[dict[str, Any]]:
        if self.option in given and not self.holds(given):
            return [
                item(
                    self.option,
                    given[self.option],
                    f"given only with {self.need}",
                    msg=f"{self.option} applies only with {self.need}: {self.why}",
                    kind="conflict",
                )
            ]
        return []


def check_rules(given: Mapping[str, Any], rules: Sequence[Excludes | OneOf | Needs]) -> None:
    """:class:`ApiError` listing every rule that ``given`` breaks."""
    errors = [e for r in rules for e in r.violation(given)]
    if errors:
        raise ApiError(errors)


# --- the library's own checks -----------------------------------------------------------


@contextmanager
def library_errors(
    fields: Mapping[str, str | tuple[str, ...]], *, default: str = "body"
) -> Iterator[None]:
    """Turn the library's input errors into an :class:`ApiError` naming the API's field.

    Parameters
    ----------
    fields : mapping
        Library field name (``ParameterError.field``, without an index) → the API's field
        (or fields, where the error concerns several: ``"duration / step"``).
    default : str
        The field named for an input error that names no field the mapping knows.
    """
    try:
        yield
    except ParameterError as e:
        name = e.name if isinstance(e, RangeError) else e.field
        api = fields.get(name, fields.get(e.field))
        index = e.index if isinstance(e, RangeError) else None
        if isinstance(e, RangeError) and e.derived is not None:
            tail = e.consequence
        else:
            tail = f"must be {e.allowed}"
        if api is None:
            raise ApiError([item(default, e.value, e.allowed, msg=str(e))]) from None
        names = (api,) if isinstance(api, str) else api
        label = names[0] if len(names) == 1 else e.field
        if index is not None and len(names) == 1:
            label = f"{label}[{index}]"
        msg = f"{label} = {_shown(e.value)}: {tail}"
        raise ApiError(
            [
                item(n, e.value, e.allowed, msg=msg, index=index if len(names) == 1 else None)
                for n in names
            ]
        ) from None
    except HeadingctlError as e:
        raise ApiError(
            [
                item(
                    default,
                    None,
                    "valid inputs",
                    msg=str(e).splitlines()[0] if str(e) else type(e).__name__,
                )
            ]
        ) from None
