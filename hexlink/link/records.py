"""Typed parameter records as numpy structured arrays, for compiled loops over many vehicles.

``records_array(records)`` turns a list of records (NamedTuples of floats, bools, ints, tuples of floats, tuples of
rows and nested records) into one structured array whose fields compiled code reads by the same names (``P.m``,
``P.kd[0]``, ``D.forces[k]``). The array shape of a field comes from its annotation (a number, a tuple of numbers, a
tuple of rows) and the longest value, or from ``shapes`` where the caller fixes it (so that every batch has one
layout, and a compiled loop one signature); shorter values are padded with zeros.
"""

from __future__ import annotations

import typing
from collections.abc import Sequence

import numpy as np


def _is_record(value) -> bool:
    return isinstance(value, tuple) and hasattr(value, "_fields")


def _rank(cls: type, name: str) -> int:
    """0 for a number, 1 for a tuple of numbers, 2 for a tuple of rows, from the field's annotation."""
    try:
        hint = typing.get_type_hints(cls).get(name)
    except (NameError, TypeError):
        hint = None
    if typing.get_origin(hint) is not tuple:
        return 0
    inner = typing.get_args(hint)[0]
    return 2 if typing.get_origin(inner) is tuple else 1


def _shape(value, rank: int) -> tuple[int, ...]:
    if rank == 2:
        return (len(value), max((len(row) for row in value), default=0))
    return (len(value),) if rank == 1 else ()


def _scalar(values: list) -> str:
    if all(isinstance(v, (bool, np.bool_)) for v in values):
        return "?"
    if all(isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in values):
        return "i8"
    return "f8"


def record_dtype(records: Sequence, shapes: dict[str, tuple[int, ...]] | None = None) -> np.dtype:
    """The structured dtype that holds every one of ``records`` (records of one NamedTuple type, None for a record
    left at zero): numbers as bools, ints or floats, tuples of numbers as float arrays of the longest one's length,
    tuples of rows as float tables of the longest one's shape (at least one row), records as nested records;
    ``shapes`` fixes the shape of the fields it names (at any depth)."""
    sample = next((r for r in records if r is not None), None)
    if sample is None:
        raise ValueError("no record to take the layout from")
    fields = []
    for k, name in enumerate(sample._fields):
        values = [r[k] for r in records if r is not None]
        if _is_record(values[0]):
            fields.append((name, record_dtype(values, shapes)))
            continue
        rank = _rank(type(sample), name)
        if rank == 0:
            fields.append((name, _scalar(values)))
            continue
        if shapes and name in shapes:
            shape = shapes[name]
            if any(any(a > b for a, b in zip(_shape(v, rank), shape)) for v in values):
                raise ValueError(f"{name}: a value is larger than the fixed shape {shape}")
        else:
            sizes = [_shape(v, rank) for v in values]
            shape = tuple(max(1, max(s[i] for s in sizes)) for i in range(rank))
        fields.append((name, "f8", shape))
    return np.dtype(fields)


def _fill(target, record, dtype: np.dtype) -> None:
    for k, name in enumerate(dtype.names):
        value = record[k]
        sub = dtype.fields[name][0]
        if sub.names is not None:
            _fill(target[name], value, sub)
        elif len(sub.shape) == 2:
            for r, row in enumerate(value):
                target[name][r, :len(row)] = row
        elif len(sub.shape) == 1:
            target[name][:len(value)] = value
        else:
            target[name] = value


def records_array(records: Sequence, shapes: dict[str, tuple[int, ...]] | None = None) -> np.ndarray:
    """One structured array of ``records`` (``record_dtype``), zeros where a record is None."""
    dtype = record_dtype(records, shapes)
    out = np.zeros(len(records), dtype=dtype)
    for i, record in enumerate(records):
        if record is not None:
            _fill(out[i], record, dtype)
    return out
