"""The one JSON encoding of stored results: numpy arrays as lists, numpy scalars as Python numbers.

>>> import numpy as np
>>> dumps({"mse": np.float32(0.5), "u": np.arange(3), "n": np.int64(2)})
'{"mse": 0.5, "u": [0, 1, 2], "n": 2}'
>>> json.dumps({"when": object()}, default=default)
Traceback (most recent call last):
...
TypeError: not JSON serialisable: object
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def default(obj: Any) -> Any:
    """``json.dumps(..., default=default)``: a numpy array as a list, a numpy scalar as its Python
    number; anything else raises TypeError naming its type."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` with ``default``; the keyword arguments go to ``json.dumps``."""
    return json.dumps(obj, default=default, **kwargs)
