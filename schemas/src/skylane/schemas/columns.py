"""Array columns of the per-tick messages: numpy arrays in memory, JSON lists on the wire.

A field typed ``Column(...)`` holds a :class:`numpy.ndarray` of a fixed dtype whose shape after the first
axis is fixed (``(3,)`` for positions) or free (``None``, e.g. one entry per base station). On validation
(a message that came over the wire, or one built with ``Model(...)``), lists and arrays are accepted, the
dtype is checked (no silent float → int truncation) and cast, the shape and bounds are checked; an array of
the right dtype is taken by reference, not copied. On ``model_dump_json`` the array becomes a (nested) JSON
list; ``nullable`` float columns write NaN as ``null`` and read ``null`` back as NaN (NaN is not JSON). The
exported JSON Schema says all of this, so a client in any language can validate a message.

In one process the messages pass by reference (the bus's local path), so an array column is never converted
to a list there; across processes a message is encoded once and decoded once (:mod:`skylane.bus.codec`, which
writes the arrays straight from their buffers: :func:`column_fields` tells it which fields are columns).
Arrays in a message are values: no service mutates an array it received or sent.

Row counts that must agree between columns (every per-UAV column has one row per ``uav_ids`` entry) are
checked by the message's own validator.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from itertools import chain
from typing import Annotated, Any, get_args

import numpy as np
from pydantic import BaseModel, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic_core import PydanticCustomError, core_schema

_JSON_ITEM = {"float64": "number", "int64": "integer", "int8": "integer", "bool": "boolean"}
#: numpy dtype kinds a column of each dtype accepts before the cast (bool is never a number here).
_KINDS = {"float64": "fiu", "int64": "iu", "int8": "iu", "bool": "b"}


@dataclass(frozen=True)
class ColumnSpec:
    """Shape and dtype of one array column (see :func:`Column`)."""

    dtype: str
    inner: tuple[int | None, ...] = ()
    nullable: bool = False
    ge: float | None = None
    le: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        # Derived once per column type (every decoded message converts each column): the row width of an
        # (n, w) float column without nulls (0 for any other column), and the number of axes.
        ok = self.dtype == "float64" and not self.nullable and len(self.inner) == 1 and self.inner[0] is not None
        object.__setattr__(self, "_flat_width", self.inner[0] if ok else 0)
        object.__setattr__(self, "_ndim", 1 + len(self.inner))

    # --- pydantic -------------------------------------------------------------------------------
    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        # JSON: pydantic-core checks the nested lists (item type, finiteness, bounds, fixed widths) in one pass,
        # then one np.array call; Python: arrays (by reference) or lists, checked here.
        return core_schema.json_or_python_schema(
            json_schema=core_schema.chain_schema(
                [self._list_schema(), core_schema.no_info_plain_validator_function(self._from_lists)]
            ),
            python_schema=core_schema.no_info_plain_validator_function(self.validate),
            serialization=core_schema.plain_serializer_function_ser_schema(
                self.to_json, when_used="json", return_schema=self._list_schema()
            ),
        )

    def _list_schema(self) -> core_schema.CoreSchema:
        bounds = {k: v for k, v in (("ge", self.ge), ("le", self.le)) if v is not None}
        if self.dtype == "float64":
            item = core_schema.float_schema(allow_inf_nan=False, **bounds)
        elif self.dtype == "bool":
            item = core_schema.bool_schema(strict=True)
        else:
            item = core_schema.int_schema(strict=True, **{k: int(v) for k, v in bounds.items()})
        if self.nullable:
            item = core_schema.nullable_schema(item)
        for n in reversed(self.inner):
            item = core_schema.list_schema(item, min_length=n, max_length=n)
        return core_schema.list_schema(item)

    def _from_lists(self, value: list) -> np.ndarray:
        """Checked nested lists (rectangular unless an inner width is free) → the array."""
        w = self._flat_width
        try:
            if w and value:  # fixed-width float rows: one flat pass (cheaper than nested np.array)
                return np.fromiter(chain.from_iterable(value), np.float64, len(value) * w).reshape(len(value), w)
            a = np.array(value, dtype=self.dtype)
        except ValueError:
            raise PydanticCustomError("column_shape", "not a rectangular array") from None
        if a.ndim != self._ndim:
            if a.size == 0 and a.ndim == 1:
                return a.reshape(0, *(n or 0 for n in self.inner))  # [] is an empty column of any rows
            raise PydanticCustomError("column_shape", "not a rectangular array")
        return a

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler) -> dict:
        item: dict[str, Any] = {"type": [_JSON_ITEM[self.dtype], "null"] if self.nullable else _JSON_ITEM[self.dtype]}
        if self.ge is not None:
            item["minimum"] = self.ge
        if self.le is not None:
            item["maximum"] = self.le
        for n in reversed(self.inner):
            item = {"type": "array", "items": item}
            if n is not None:
                item["minItems"] = item["maxItems"] = n
        out: dict[str, Any] = {"type": "array", "items": item}
        shape = ", ".join(["n", *("*" if n is None else str(n) for n in self.inner)])
        null = "; null = none (NaN in memory)" if self.nullable else ""
        out["description"] = f"{self.description} [array column: shape ({shape}), {self.dtype}{null}]".strip()
        return out

    # --- validation and serialization -------------------------------------------------------------
    def validate(self, value: Any) -> np.ndarray:
        dt = np.dtype(self.dtype)
        if isinstance(value, np.ndarray) and value.dtype == dt:
            a = value  # by reference
        else:
            try:
                a = np.asarray(value)
                if a.dtype == object and self.nullable:  # JSON nulls in a float column
                    a = np.asarray(value, dtype=np.float64)
            except (ValueError, TypeError):
                raise PydanticCustomError("column_shape", "not a rectangular array") from None
            if a.size and a.dtype.kind not in _KINDS[self.dtype]:
                raise PydanticCustomError(
                    "column_dtype", "expected {want} values, got {got}", {"want": self.dtype, "got": str(a.dtype)}
                )
            a = a.astype(dt, copy=False)
        if a.size == 0 and a.ndim == 1 and self.inner:
            a = a.reshape(0, *(n or 0 for n in self.inner))  # [] is an empty column of any rows
        if a.ndim != 1 + len(self.inner) or any(
            n is not None and s != n for s, n in zip(a.shape[1:], self.inner, strict=True)
        ):
            want = ", ".join(["n", *("*" if n is None else str(n) for n in self.inner)])
            raise PydanticCustomError(
                "column_shape", "expected shape ({want}), got {got}", {"want": want, "got": str(a.shape)}
            )
        if dt.kind == "f" and a.size and (np.isinf(a) if self.nullable else ~np.isfinite(a)).any():
            raise PydanticCustomError("column_finite", "values must be finite (nulls where allowed)")
        if a.size and (self.ge is not None or self.le is not None):
            v = a[~np.isnan(a)] if self.nullable else a
            if v.size and ((self.ge is not None and v.min() < self.ge) or (self.le is not None and v.max() > self.le)):
                raise PydanticCustomError(
                    "column_bounds", "values outside [{ge}, {le}]", {"ge": self.ge, "le": self.le}
                )
        return a

    def to_json(self, a: np.ndarray) -> list:
        """The nested lists (NaN stays NaN here; the typed return schema writes it as JSON null)."""
        return a.tolist()


def Column(
    dtype: str,
    *inner: int | None,
    nullable: bool = False,
    ge: float | None = None,
    le: float | None = None,
    description: str = "",
) -> Any:
    """The annotated type of an array column: ``Column("float64", 3)`` is an (n, 3) float64 array."""
    if dtype not in _JSON_ITEM:
        raise ValueError(f"column dtype {dtype!r} is not one of {sorted(_JSON_ITEM)}")
    if nullable and dtype != "float64":
        raise ValueError("only float64 columns can be nullable (NaN in memory)")
    return Annotated[np.ndarray, ColumnSpec(dtype, tuple(inner), nullable, ge, le, description)]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        )
    return a == b


class ColumnsEq:
    """Mixin for messages with array columns: ``==`` compares the arrays by value (pydantic's own ``==``
    would ask an array for its truth value)."""

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BaseModel) or type(other) is not type(self):
            return NotImplemented
        mine, theirs = self.__dict__, other.__dict__
        return mine.keys() == theirs.keys() and all(_same(v, theirs[k]) for k, v in mine.items())

    __hash__ = None  # type: ignore[assignment]


@cache
def column_fields(model: type[BaseModel]) -> frozenset[str]:
    """Names of ``model``'s own array-column fields (``Column(...)``, optional or not), once per class: the
    fields the bus's codec writes straight from the arrays."""

    def has_spec(tp: Any, metadata: tuple | list = ()) -> bool:
        if any(isinstance(m, ColumnSpec) for m in (*metadata, *getattr(tp, "__metadata__", ()))):
            return True
        return any(has_spec(a) for a in get_args(tp))

    return frozenset(n for n, f in model.model_fields.items() if has_spec(f.annotation, f.metadata))
