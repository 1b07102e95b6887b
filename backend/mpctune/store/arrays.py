"""Compact array encoding: little-endian float64 bytes, never pickles."""

from __future__ import annotations

import numpy as np

from mpctune.errors import InvalidInputError
from mpctune.store.records import FloatArray

_DTYPE = np.dtype("<f8")


def encode(values: object, *, shape: tuple[int, ...], name: str) -> bytes:
    """Check ``values`` has ``shape`` (-1 = any length) and finite entries; return its bytes.

    Raises
    ------
    InvalidInputError
        Wrong shape or non-finite entries, naming ``name``.
    """
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != len(shape) or any(
        want not in (-1, got) for want, got in zip(shape, array.shape, strict=True)
    ):
        raise InvalidInputError(f"{name}: expected shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InvalidInputError(f"{name}: contains NaN or infinite values")
    return array.astype(_DTYPE, copy=False).tobytes()


def decode(blob: bytes, shape: tuple[int, ...]) -> FloatArray:
    """The read-only float64 array of ``shape`` stored in ``blob``."""
    array = np.frombuffer(blob, dtype=_DTYPE).reshape(shape).astype(np.float64)
    array.setflags(write=False)
    return array
