"""The bus's codec: a message → its JSON bytes, and JSON bytes → a validated message (one owner of both).

Every message crosses processes as the JSON its pydantic model describes (``schemas/json``). Decoding is
pydantic-core's ``model_validate_json`` for every message (the array columns' own JSON validation, see
:mod:`skylane.schemas.columns`). Encoding is pydantic-core's too, except for a message with array columns
(the per-tick messages): orjson writes its numpy arrays straight from their buffers (NaN as ``null``, as
pydantic does) and its other fields as pydantic's JSON mode gives them, in field order, so the bytes are
``model_dump_json()``'s without converting each array to Python lists first.
"""

from __future__ import annotations

from functools import cache
from typing import TypeVar

import numpy as np
import orjson
from pydantic import BaseModel, ValidationError

from skylane.schemas.columns import column_fields

M = TypeVar("M", bound=BaseModel)

_NUMPY = orjson.OPT_SERIALIZE_NUMPY


#: Array dtypes orjson writes with the values ``tolist()`` gives (a float32 array it would write in float32's
#: shortest form, which reads back as another float64 than pydantic's output).
_EXACT = frozenset(np.dtype(t) for t in (np.float64, np.int64, np.int32, np.int16, np.int8, np.uint8, np.bool_))


def _as_list(obj: object) -> object:
    """orjson's fallback: an array it does not write itself (not C-contiguous) as lists."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot encode {type(obj).__name__}")


@cache
def _columns_plan(cls: type[BaseModel]) -> tuple[frozenset[str], tuple[str, ...]] | None:
    """(column fields, field order) of a model the orjson path writes; None for pydantic's own path (no
    columns, or a computed/excluded field whose place in the output only pydantic knows)."""
    cols = column_fields(cls)
    if not cols or cls.model_computed_fields or any(f.exclude for f in cls.model_fields.values()):
        return None
    return cols, tuple(cls.model_fields)


def encode(msg: BaseModel) -> bytes:
    """The message as JSON bytes (the same bytes ``model_dump_json`` writes)."""
    plan = _columns_plan(type(msg))
    if plan is None:
        return msg.__pydantic_serializer__.to_json(msg)
    cols, order = plan
    rest = msg.__pydantic_serializer__.to_python(msg, mode="json", exclude=cols)
    values = msg.__dict__
    body = {k: values[k] if k in cols else rest[k] for k in order}
    for k in cols:  # an array orjson would write in another dtype's form goes as tolist()'s values
        v = body[k]
        if type(v) is np.ndarray and v.dtype not in _EXACT:
            body[k] = v.tolist()
    return orjson.dumps(body, option=_NUMPY, default=_as_list)


def _short(err: ValidationError) -> str:
    parts = []
    for e in err.errors()[:5]:
        loc = ".".join(str(x) for x in e["loc"]) or "<root>"
        parts.append(f"{loc}: {e['msg']}")
    more = err.error_count() - len(parts)
    return "; ".join(parts) + (f"; … {more} more" if more > 0 else "")


def decode(model: type[M], payload: bytes) -> M:
    """Validate a JSON payload as ``model``; raise ``ValueError`` naming the fields that are wrong."""
    try:
        return model.model_validate_json(payload)
    except ValidationError as err:
        raise ValueError(f"invalid {model.__name__}: {_short(err)}") from None
