"""JSON outputs (``summary.json`` and metadata): a JSON-safe copy of the data, written atomically."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_text


def json_safe(value: Any) -> Any:
    """JSON-safe copy: non-finite floats become None, numpy scalars plain numbers, keys strings."""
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
