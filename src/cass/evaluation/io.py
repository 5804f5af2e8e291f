"""Reading, validating and writing NOCS result pickles (one per frame).

A result record is a dict with these keys (``G`` ground truths, ``P`` predictions):

- ``gt_class_ids`` ``(G,)``: class ids 1..6 (:mod:`cass.categories`).
- ``gt_RTs`` ``(G, 4, 4)``: sRT object-to-camera, metres, last row exactly (0, 0, 0, 1).
- ``gt_scales`` ``(G, 3)``: box extents in the object frame (>= 0).
- ``gt_handle_visibility`` ``(G,)``, optional: 0 where a mug's handle is hidden (default:
  all 1, as SPD's loader does when the key is missing).
- ``pred_class_ids`` ``(P,)``, ``pred_RTs`` ``(P, 4, 4)``, ``pred_scales`` ``(P, 3)``: as
  for the ground truth.
- ``pred_scores`` ``(P,)``: detection scores (used for ranking only).
- ``pred_clouds``, optional: ``P`` entries, each an ``(M, 3)`` reconstruction in the
  canonical object frame, metres, or ``None``; ``gt_clouds``, optional: ``G`` entries,
  each the ``(K, 3)`` ground-truth model cloud in the same frame, or ``None``. Both are
  needed for the reconstruction metrics.
- ``gt_bboxes`` / ``pred_bboxes`` ``(N, 4)``, optional: 2D boxes (y1, x1, y2, x2); not used.
- ``gt_instance_ids`` ``(G,)``, ``pred_track_ids`` ``(P,)`` and ``gt_moved`` ``(G,)`` (1 for
  an object moved during its video sequence), optional: read by the tracking metrics
  (:mod:`cass.tracking.metrics`) only.

Poses may carry scale (``s*R``) with normalised extents, or be rigid with metric extents:
only the box they place in the camera frame is scored. Arrays may be float32 or float64;
they are converted to float64 (the reference evaluates float32 matrices partly in float32,
so for float32 inputs its error values may differ from ours in the last bits).

A pickle may hold one record or a list of records. Pickles can run code when loaded: read
only files you trust.
"""

from __future__ import annotations

import os
import pickle
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cass.categories import CATEGORIES
from cass.errors import InputError

__all__ = [
    "REQUIRED_KEYS",
    "OPTIONAL_KEYS",
    "RESULT_GLOB",
    "FrameResult",
    "validate_record",
    "keep_classes",
    "find_result_files",
    "read_result_records",
    "load_result_file",
    "load_results",
    "save_result",
]

REQUIRED_KEYS = (
    "gt_class_ids",
    "gt_RTs",
    "gt_scales",
    "pred_class_ids",
    "pred_RTs",
    "pred_scales",
    "pred_scores",
)
OPTIONAL_KEYS = ("gt_handle_visibility", "pred_clouds", "gt_clouds", "gt_bboxes", "pred_bboxes")
RESULT_GLOB = "results_*.pkl"

_MAX_CLASS_ID = max(c.id for c in CATEGORIES)


@dataclass(frozen=True)
class FrameResult:
    """One validated frame. Arrays are float64 / int64 except ``pred_scores``.

    Attributes:
        source: where the record came from (file name, or a label), for messages.
        gt_class_ids: ``(G,)`` int64.
        gt_RTs: ``(G, 4, 4)`` float64.
        gt_scales: ``(G, 3)`` float64.
        gt_handle_visible: ``(G,)`` bool (False: a mug whose handle is hidden).
        pred_class_ids: ``(P,)`` int64.
        pred_RTs: ``(P, 4, 4)`` float64.
        pred_scales: ``(P, 3)`` float64.
        pred_scores: ``(P,)`` in the dtype they were stored with (the reference sorts them
            in that dtype, which decides how exact ties are ordered).
        pred_clouds: ``P`` entries, each ``(M, 3)`` float64 or None; None if absent.
        gt_clouds: ``G`` entries, each ``(K, 3)`` float64 or None; None if absent.
    """

    source: str
    gt_class_ids: np.ndarray
    gt_RTs: np.ndarray
    gt_scales: np.ndarray
    gt_handle_visible: np.ndarray
    pred_class_ids: np.ndarray
    pred_RTs: np.ndarray
    pred_scales: np.ndarray
    pred_scores: np.ndarray
    pred_clouds: tuple | None = None
    gt_clouds: tuple | None = None


def _array(record: Mapping, key: str, source: str) -> np.ndarray:
    try:
        value = record[key]
    except KeyError:
        raise InputError(
            f"{source}: missing key {key!r} (a NOCS result record needs "
            + ", ".join(repr(k) for k in REQUIRED_KEYS)
            + ")"
        ) from None
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{source}: key {key!r}: not an array ({exc})") from None
    if arr.dtype == object:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (ValueError, TypeError):
            raise InputError(f"{source}: key {key!r}: expected a numeric array") from None
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{source}: key {key!r}: expected a numeric array, got dtype {arr.dtype}")
    return arr


def _shaped(arr: np.ndarray, key: str, source: str, n: int | None, tail: tuple) -> np.ndarray:
    """Check ``arr`` has shape ``(n, *tail)``; an empty input becomes ``(0, *tail)``."""
    if arr.size == 0 and (n is None or n == 0):
        return np.zeros((0,) + tail, dtype=arr.dtype)
    want = ("N",) + tail if n is None else (n,) + tail
    if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail or (n is not None and len(arr) != n):
        extra = "" if n is None else f" with N = {n}"
        raise InputError(
            f"{source}: key {key!r}: expected shape ({', '.join(map(str, want))}){extra}, "
            f"got {tuple(arr.shape)}"
        )
    return arr


def _finite(arr: np.ndarray, key: str, source: str) -> None:
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(
            f"{source}: key {key!r}: non-finite value {float(arr[bad])} at index {bad}"
        )


def _class_ids(record: Mapping, key: str, source: str) -> np.ndarray:
    arr = _shaped(_array(record, key, source), key, source, None, ())
    if arr.dtype.kind == "f":
        _finite(arr, key, source)
        if not np.array_equal(arr, np.round(arr)):
            raise InputError(f"{source}: key {key!r}: class ids must be integers, got {arr}")
    ids = arr.astype(np.int64)
    bad = (ids < 1) | (ids > _MAX_CLASS_ID)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{source}: key {key!r}[{k}]: class id {ids[k]} out of range; expected 1.."
            f"{_MAX_CLASS_ID} ({', '.join(f'{c.id}={c.name}' for c in CATEGORIES)})"
        )
    return ids


def _poses(record: Mapping, key: str, source: str, n: int) -> np.ndarray:
    arr = _shaped(_array(record, key, source), key, source, n, (4, 4))
    arr = arr.astype(np.float64)
    _finite(arr, key, source)
    wrong = ~np.all(arr[:, 3, :] == np.array([0.0, 0.0, 0.0, 1.0]), axis=1)
    if wrong.any():
        k = int(np.flatnonzero(wrong)[0])
        raise InputError(
            f"{source}: key {key!r}[{k}]: last row must be (0, 0, 0, 1), got "
            f"{tuple(float(v) for v in arr[k, 3])}"
        )
    return arr


def _scales(record: Mapping, key: str, source: str, n: int) -> np.ndarray:
    arr = _shaped(_array(record, key, source), key, source, n, (3,)).astype(np.float64)
    _finite(arr, key, source)
    if (arr < 0).any():
        k = int(np.argwhere(arr < 0)[0, 0])
        raise InputError(f"{source}: key {key!r}[{k}]: extents must be >= 0, got {arr[k]}")
    return arr


def _clouds(record: Mapping, key: str, source: str, n: int) -> tuple | None:
    if key not in record or record[key] is None:
        return None
    value = record[key]
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{source}: key {key!r}: expected a list of (M, 3) clouds") from None
    if len(items) != n:
        raise InputError(f"{source}: key {key!r}: expected {n} clouds, got {len(items)}")
    out = []
    for k, item in enumerate(items):
        if item is None:
            out.append(None)
            continue
        try:
            cloud = np.asarray(item, dtype=np.float64)
        except (ValueError, TypeError):
            raise InputError(f"{source}: key {key!r}[{k}]: expected an (M, 3) array") from None
        if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0:
            raise InputError(
                f"{source}: key {key!r}[{k}]: expected shape (M, 3) with M >= 1, "
                f"got {tuple(cloud.shape)}"
            )
        _finite(cloud, f"{key}[{k}]", source)
        out.append(cloud)
    return tuple(out)


def validate_record(record: Mapping, source: str = "<record>") -> FrameResult:
    """Check one result record and convert it to a :class:`FrameResult`.

    Args:
        record: a dict with the keys in this module's docstring.
        source: a label (usually the file name) used in error messages.

    Returns:
        The validated frame.

    Raises:
        InputError: naming ``source`` and the key, for a missing key, a wrong shape, a
            non-finite value, a last row other than (0, 0, 0, 1), a class id out of range,
            negative extents or a length mismatch.
    """
    if isinstance(record, FrameResult):
        return record
    if not isinstance(record, Mapping):
        raise InputError(f"{source}: expected a dict of NOCS result arrays, got {type(record)}")
    gt_ids = _class_ids(record, "gt_class_ids", source)
    pred_ids = _class_ids(record, "pred_class_ids", source)
    n_gt, n_pred = len(gt_ids), len(pred_ids)
    gt_RTs = _poses(record, "gt_RTs", source, n_gt)
    pred_RTs = _poses(record, "pred_RTs", source, n_pred)
    gt_scales = _scales(record, "gt_scales", source, n_gt)
    pred_scales = _scales(record, "pred_scales", source, n_pred)
    scores = _shaped(_array(record, "pred_scores", source), "pred_scores", source, n_pred, ())
    _finite(scores, "pred_scores", source)
    if record.get("gt_handle_visibility") is None:
        visible = np.ones(n_gt, dtype=bool)
    else:
        hv = _array(record, "gt_handle_visibility", source)
        hv = _shaped(hv, "gt_handle_visibility", source, n_gt, ())
        visible = hv != 0
    return FrameResult(
        source=source,
        gt_class_ids=gt_ids,
        gt_RTs=gt_RTs,
        gt_scales=gt_scales,
        gt_handle_visible=np.asarray(visible, dtype=bool),
        pred_class_ids=pred_ids,
        pred_RTs=pred_RTs,
        pred_scales=pred_scales,
        pred_scores=scores,
        pred_clouds=_clouds(record, "pred_clouds", source, n_pred),
        gt_clouds=_clouds(record, "gt_clouds", source, n_gt),
    )


def keep_classes(frame: FrameResult, class_ids) -> FrameResult:
    """``frame`` with only the ground truths and predictions of ``class_ids`` (order kept)."""
    wanted = np.asarray(sorted(int(c) for c in class_ids), dtype=np.int64)
    gt = np.isin(frame.gt_class_ids, wanted)
    pred = np.isin(frame.pred_class_ids, wanted)

    def clouds(values, keep):
        return None if values is None else tuple(v for v, k in zip(values, keep, strict=True) if k)

    return replace(
        frame,
        gt_class_ids=frame.gt_class_ids[gt],
        gt_RTs=frame.gt_RTs[gt],
        gt_scales=frame.gt_scales[gt],
        gt_handle_visible=frame.gt_handle_visible[gt],
        pred_class_ids=frame.pred_class_ids[pred],
        pred_RTs=frame.pred_RTs[pred],
        pred_scales=frame.pred_scales[pred],
        pred_scores=frame.pred_scores[pred],
        pred_clouds=clouds(frame.pred_clouds, pred),
        gt_clouds=clouds(frame.gt_clouds, gt),
    )


def find_result_files(directory: str | os.PathLike) -> list[Path]:
    """The ``results_*.pkl`` files of a directory, in the reference's (sorted) order.

    Raises:
        InputError: if the directory does not exist or holds no result pickle.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory (expected a folder of {RESULT_GLOB})")
    files = sorted(directory.glob(RESULT_GLOB), key=lambda p: str(p))
    if not files:
        raise InputError(f"{directory}: no {RESULT_GLOB} files found")
    return files


def _unpickle(path: Path):
    try:
        with open(path, "rb") as f:
            return pickle.load(f)
    except UnicodeDecodeError:
        # Python 2 pickles of numpy arrays need latin1.
        with open(path, "rb") as f:
            return pickle.load(f, encoding="latin1")


def read_result_records(path: str | os.PathLike) -> list:
    """The records of one result pickle as stored (a record or a list of records), not
    validated (for keys :class:`FrameResult` does not keep, such as ``gt_bboxes``).

    Raises:
        InputError: naming the file, if it cannot be unpickled.
    """
    path = Path(path)
    try:
        content = _unpickle(path)
    except (FileNotFoundError, PermissionError, IsADirectoryError):
        raise
    except Exception as exc:  # any unpickling failure; the message names the file
        raise InputError(f"{path}: cannot read the pickle ({type(exc).__name__}: {exc})") from None
    return content if isinstance(content, list) else [content]


def load_result_file(path: str | os.PathLike) -> list[FrameResult]:
    """Read and validate one result pickle (a record or a list of records).

    Raises:
        InputError: naming the file, if it cannot be unpickled or a record is invalid.
    """
    records = read_result_records(path)
    if len(records) == 1:
        return [validate_record(records[0], str(path))]
    return [validate_record(r, f"{path}[{k}]") for k, r in enumerate(records)]


def load_results(directory: str | os.PathLike) -> Iterator[FrameResult]:
    """Yield the validated frames of a directory of ``results_*.pkl`` files, in order."""
    for path in find_result_files(directory):
        yield from load_result_file(path)


def save_result(path: str | os.PathLike, record: Mapping) -> Path:
    """Write one result record as a pickle, atomically (temp file, then rename).

    Args:
        path: destination, conventionally ``<dir>/results_<split>_<scene>_<frame>.pkl``.
        record: the dict of arrays (validated first).

    Returns:
        The path written.
    """
    path = Path(path)
    validate_record(record, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".pkl")
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump(dict(record), f, protocol=pickle.HIGHEST_PROTOCOL)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
