"""Reading the pickles of the NOCS-family releases, with errors that name the file and key.

Pickles can run code when loaded: read only files you trust.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

from cass.errors import InputError

__all__ = ["load_pickle", "require_keys", "array_of"]


def load_pickle(path: str | Path) -> dict:
    """Unpickle a dict (Python 3 pickles, or Python 2 ones of numpy arrays via latin1).

    Raises:
        InputError: naming the file, when it cannot be unpickled or holds another type.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            try:
                data = pickle.load(f)
            except UnicodeDecodeError:  # a Python 2 pickle of numpy arrays
                f.seek(0)
                data = pickle.load(f, encoding="latin1")
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as exc:  # any unpickling failure (truncated, not a pickle, unknown class)
        raise InputError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a dict, got {type(data).__name__}")
    return data


def require_keys(data: dict, path, keys: tuple[str, ...], what: str = "") -> None:
    """Raise :class:`InputError` naming the file and the missing keys (and ``what`` the
    file should be) when ``data`` lacks any of ``keys``."""
    missing = [k for k in keys if k not in data]
    if missing:
        kind = f" ({what})" if what else ""
        raise InputError(f"{path}: missing key(s) {missing}{kind}; it has {sorted(data)}")


def array_of(data: dict, path, key: str, tail: tuple[int, ...], n: int | None, dtype) -> np.ndarray:
    """``data[key]`` as an array of shape ``(n, *tail)`` (``n`` rows, any count if None).

    A flat array of ``n * prod(tail)`` values is reshaped (NOCS and SPD store some per-row
    arrays as lists).

    Raises:
        InputError: naming the file and key, for a missing value, a non-numeric array or
            another shape.
    """
    value = data.get(key)
    if value is None:
        raise InputError(f"{path}: key {key!r} is missing or None")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: key {key!r}: not a numeric array ({exc})") from None
    size = int(np.prod(tail)) if tail else 1
    if n is None:
        ok = arr.size == 0 or (arr.ndim == 1 + len(tail) and arr.shape[1:] == tuple(tail))
        rows = arr.size // size if size else 0
    else:
        ok, rows = arr.size == n * size, n
    if not ok:
        want = ", ".join(str(v) for v in ((n if n is not None else "N"), *tail))
        raise InputError(f"{path}: key {key!r}: expected shape ({want}), got {arr.shape}")
    return arr.reshape((rows, *tail))
