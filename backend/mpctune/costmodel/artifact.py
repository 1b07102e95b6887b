"""The on-disk / in-database format of a cost model: plain tensors plus one JSON document.

An artifact is a ``torch.save`` of a dictionary holding only plain types::

    {"format": "mpctune-costmodel", "format_version": 1,
     "meta": "<JSON text>", "tensors": {name: torch.Tensor, ...}}

and is read back with ``torch.load(..., weights_only=True)``, which refuses anything but
tensors and primitive containers, so loading an artifact never runs code.  Arrays keep their
dtype (float64 weights and scalers), so a loaded model predicts bit-identically.
"""

from __future__ import annotations

import io
import json
import platform
from importlib import metadata
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError

FORMAT = "mpctune-costmodel"
FORMAT_VERSION = 1


def library_versions() -> dict[str, str]:
    """Versions of Python and the libraries a prediction depends on."""
    out = {"python": platform.python_version()}
    for name in ("mpctune", "numpy", "scipy", "torch"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def pack(tensors: dict[str, torch.Tensor | NDArray[Any]], meta: dict[str, Any]) -> bytes:
    """Serialise named arrays and a JSON-ready document into artifact bytes."""
    plain = {
        name: torch.as_tensor(np.asarray(value) if not isinstance(value, torch.Tensor) else value)
        .detach()
        .clone()
        .contiguous()
        for name, value in tensors.items()
    }
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "meta": json.dumps(meta, allow_nan=False, sort_keys=True),
        "tensors": plain,
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def unpack(data: bytes) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Inverse of :func:`pack`.

    Raises
    ------
    InvalidInputError
        Not an artifact, unsafe content, or an unknown format version.
    """
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for bad bytes
        raise InvalidInputError(f"not a cost-model artifact: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise InvalidInputError("not a cost-model artifact (format tag missing)")
    if payload.get("format_version") != FORMAT_VERSION:
        raise InvalidInputError(
            f"cost-model artifact format {payload.get('format_version')} is not supported "
            f"(this version reads {FORMAT_VERSION})"
        )
    tensors = payload["tensors"]
    meta = json.loads(payload["meta"])
    if not isinstance(tensors, dict) or not isinstance(meta, dict):
        raise InvalidInputError("cost-model artifact is malformed")
    return tensors, meta
