"""Arrow arrays built from their buffers, for the writing path of a single run.

``pa.array`` asks pyarrow's pandas shim whether its input is a pandas object, and that
first question imports pandas (+45 MB RSS, ~0.3 s: issue 15), whatever the input; so a
run would import pandas the moment it built its first part. These builders make the same
arrays (type, values, nulls) from numpy buffers with ``pa.Array.from_buffers``, which asks
nothing. Each returns None for a value it does not know how to lay out (then the caller
uses ``pa.array``, as before: its conversion and its error for a bad value).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa

_INT32_MAX = 2**31 - 1
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _validity(valid: np.ndarray) -> pa.Buffer | None:
    """The validity bitmap of a bool mask (None: no nulls)."""
    if valid.all():
        return None
    return pa.py_buffer(np.packbits(valid, bitorder="little"))


def float64_array(values: Any, *, nan_is_null: bool = False) -> pa.Array:
    """float64 values (``nan_is_null``: NaN as null, ``pa.array(..., from_pandas=True)``)."""
    a = np.ascontiguousarray(np.asarray(values, dtype=np.float64))
    if a.ndim != 1:
        raise ValueError(f"a column must be one-dimensional, got shape {a.shape}")
    bitmap, nulls = None, 0
    if nan_is_null and len(a):
        valid = ~np.isnan(a)
        bitmap = _validity(valid)
        nulls = int(len(a) - np.count_nonzero(valid)) if bitmap is not None else 0
    return pa.Array.from_buffers(pa.float64(), len(a), [bitmap, pa.py_buffer(a)],
                                 null_count=nulls)


def int64_array(values: Sequence[Any]) -> pa.Array | None:
    """int64 from Python/numpy ints and None (null); None for anything else."""
    out = np.zeros(len(values), np.int64)
    valid = np.ones(len(values), bool)
    for i, v in enumerate(values):
        if v is None:
            valid[i] = False
        elif isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) \
                and _INT64_MIN <= int(v) <= _INT64_MAX:
            out[i] = int(v)
        else:
            return None
    bitmap = _validity(valid) if len(values) else None
    nulls = int(len(values) - np.count_nonzero(valid)) if bitmap is not None else 0
    return pa.Array.from_buffers(pa.int64(), len(out), [bitmap, pa.py_buffer(out)],
                                 null_count=nulls)


def bool_array(values: Sequence[Any] | np.ndarray) -> pa.Array | None:
    """bool from Python/numpy bools and None (null); None for anything else."""
    if isinstance(values, np.ndarray) and values.dtype == np.bool_ and values.ndim == 1:
        bits = np.asarray(values)
        valid = np.ones(len(bits), bool)
    else:
        bits = np.zeros(len(values), bool)
        valid = np.ones(len(values), bool)
        for i, v in enumerate(values):
            if v is None:
                valid[i] = False
            elif v is True or v is False or isinstance(v, np.bool_):
                bits[i] = bool(v)
            else:
                return None
    data = pa.py_buffer(np.packbits(bits, bitorder="little"))
    bitmap = _validity(valid) if len(bits) else None
    nulls = int(len(bits) - np.count_nonzero(valid)) if bitmap is not None else 0
    return pa.Array.from_buffers(pa.bool_(), len(bits), [bitmap, data], null_count=nulls)


def string_array(values: Sequence[Any], *, large: bool = False) -> pa.Array | None:
    """utf-8 strings (``large``: 64-bit offsets) from str and None (null); None for
    anything else (or a column past 2 GiB of 32-bit offsets)."""
    enc: list[bytes] = []
    valid = np.ones(len(values), bool)
    for i, v in enumerate(values):
        if v is None:
            valid[i] = False
            enc.append(b"")
        elif isinstance(v, str):
            try:
                enc.append(v.encode("utf-8"))
            except UnicodeEncodeError:  # a lone surrogate: pa.array's error
                return None
        else:
            return None
    data = b"".join(enc)
    if not large and len(data) > _INT32_MAX:
        return None
    offsets = np.zeros(len(enc) + 1, np.int64 if large else np.int32)
    if enc:
        np.cumsum(np.fromiter(map(len, enc), np.int64, len(enc)), dtype=offsets.dtype,
                  out=offsets[1:])
    bitmap = _validity(valid) if len(enc) else None
    nulls = int(len(enc) - np.count_nonzero(valid)) if bitmap is not None else 0
    return pa.Array.from_buffers(pa.large_string() if large else pa.string(), len(enc),
                                 [bitmap, pa.py_buffer(offsets), pa.py_buffer(data)],
                                 null_count=nulls)


def nulls(n: int) -> pa.Array:
    """``n`` nulls of Arrow's null type (``pa.nulls(n)``)."""
    return pa.Array.from_buffers(pa.null(), n, [None], null_count=n)


def to_numpy(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column as numpy without pandas (``ChunkedArray.to_numpy`` imports it): float64
    with nulls as NaN, from its buffer; bool without nulls as bool; anything else as an
    object array of its Python values (None for null)."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    n = len(arr)
    if pa.types.is_float64(arr.type):
        buf = arr.buffers()[1]
        out = np.frombuffer(buf, np.float64, count=n, offset=arr.offset * 8).copy() \
            if buf is not None else np.full(n, np.nan)
        if arr.null_count:
            out[~_valid_mask(arr)] = np.nan
        return out
    values = arr.to_pylist()
    if pa.types.is_boolean(arr.type) and not arr.null_count:
        return np.asarray(values, bool)
    out = np.empty(n, object)
    out[:] = values
    return out


def _valid_mask(arr: pa.Array) -> np.ndarray:
    bitmap = arr.buffers()[0]
    if bitmap is None:
        return np.ones(len(arr), bool)
    bits = np.unpackbits(np.frombuffer(bitmap, np.uint8), bitorder="little")
    return bits[arr.offset:arr.offset + len(arr)].astype(bool)
