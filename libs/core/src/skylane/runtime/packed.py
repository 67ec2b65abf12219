"""Packed parameter vectors for compiled kernels: one ordered field list, named indices, one packing function.

A numba kernel takes its constants as one float64 vector (each array argument costs call overhead). The
layout is declared once, as ``(name, size)`` pairs in order; :class:`ParamLayout` derives every field's
start index (an :class:`enum.IntEnum`, which numba reads as a compile-time constant: ``p[P.mass_kg]``,
``p[P.inertia:P.inertia + 3]``) and packs a vector from values given by name, checking that every field is
there with its size. Adding a parameter is one edit: a line in the field list (and its value where the
vector is packed, which the packing check demands).
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

import numpy as np


class ParamLayout:
    """The layout of one kernel's parameter vector."""

    def __init__(self, name: str, fields: Iterable[tuple[str, int]]) -> None:
        self.fields = tuple((str(f), int(k)) for f, k in fields)
        starts: dict[str, int] = {}
        n = 0
        for field, size in self.fields:
            if size < 1:
                raise ValueError(f"{name}: field {field!r} has size {size}; every field needs at least one entry")
            if field in starts or field == "LEN":
                raise ValueError(f"{name}: field {field!r} appears twice (or is the reserved name LEN)")
            starts[field] = n
            n += size
        self.size = n
        #: Start index of every field, plus LEN (the vector's length); aliases where starts coincide never
        #: happen since every field has a size ≥ 1.
        self.index = IntEnum(name, {**starts, "LEN": n})

    def pack(self, **values: float | Iterable[float]) -> np.ndarray:
        """The float64 vector (size,) of ``values`` (one per field: a number, or a sequence of the field's size)."""
        missing = [f for f, _ in self.fields if f not in values]
        extra = sorted(set(values) - {f for f, _ in self.fields})
        if missing or extra:
            raise ValueError(f"{self.index.__name__}: missing fields {missing}, unknown fields {extra}")
        out = np.empty(self.size, dtype=np.float64)
        for field, size in self.fields:
            v = np.asarray(values[field], dtype=np.float64).reshape(-1)
            if v.size != size:
                raise ValueError(f"{self.index.__name__}.{field}: {v.size} values, the layout has {size}")
            start = self.index[field]
            out[start : start + size] = v
        return out
