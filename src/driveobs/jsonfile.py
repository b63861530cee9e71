"""JSON outputs (``summary.json`` and metadata): a JSON-safe copy of the data, written atomically.

Summaries are frozen dataclasses; :func:`json_safe` is their one path to JSON: a dataclass becomes an object
with its fields in order (a field declared with ``metadata=OMIT_IF_NONE`` is left out while it is ``None``;
``metadata={"json_name": "from"}`` gives a key that is not a Python name).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .atomic import write_text

#: ``dataclasses.field(default=None, metadata=OMIT_IF_NONE)``: the field is not written while it is ``None``
OMIT_IF_NONE: Mapping[str, bool] = MappingProxyType({"json_omit_if_none": True})


def json_safe(value: Any) -> Any:
    """JSON-safe copy: dataclasses become objects (fields in order), non-finite floats None, numpy scalars
    plain numbers, keys strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.metadata.get("json_name", f.name): json_safe(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not (f.metadata.get("json_omit_if_none") and getattr(value, f.name) is None)
        }
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON, atomically (:func:`driveobs.atomic.atomic_path`)."""
    text = json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n"
    return write_text(path, text)
