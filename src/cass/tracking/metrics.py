"""Tracking metrics over sequences of NOCS result records (numpy only, no torch).

Per frame, each ground-truth object is matched with at most one prediction of its class: an
assignment minimising the distance of the box centres, among the predictions whose centre
lies within half the object's box diagonal. Over the ground-truth object-frames:

- ``5deg5cm``: % matched with rotation error <= 5 deg and translation error <= 5 cm (an
  unmatched object counts as a failure), as 6-PACK, CAPTRA and BundleTrack report it;
- ``rot_deg`` / ``trans_cm``: mean errors of the matched ones (medians beside them), with
  the NOCS symmetry rule (:mod:`cass.evaluation.pose_error`);
- ``iou25``: % whose match has 3D IoU > 0.25 (legacy IoU, as ``cass evaluate``);
- ``matched``: % with a match at all;
- ``id_switches``: times an object's matched track id differs from the one it was last
  matched to (records with ``pred_track_ids`` only);
- ``identity_kept``: % of the objects (one per sequence and instance) matched in at least
  90% of their frames and to a single track id over the whole sequence;
- ``no_switch``: % of the objects matched at all that were matched to a single track id;
- ``jitter_deg`` / ``jitter_mm``: mean frame-to-frame change of the pose error, in the
  object's frame, between consecutive frames matched (to the same track): for an object at
  rest, the frame-to-frame wobble of its estimate (for a symmetric one, of its axis).

Where the records say which objects are moved during their sequence (``gt_moved``, as
``cass generate --video --moved`` writes it), ``motion`` holds the same metrics for the
moved objects and for those at rest, apart.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping

import numpy as np
from scipy.optimize import linear_sum_assignment

from cass.categories import by_id, by_name, is_symmetric
from cass.evaluation.iou import symmetric_box_iou
from cass.evaluation.pose_error import remove_scale, rotation_error_deg, translation_error_cm

__all__ = [
    "TrackingEvaluator",
    "match_frame",
    "evaluate_records",
    "evaluate_folder",
    "frame_key",
    "KEPT_FRACTION",
]

KEPT_FRACTION = 0.9  # an object's identity is kept if matched in this share of its frames


def match_frame(
    gt_class_ids: np.ndarray,
    gt_RTs: np.ndarray,
    pred_class_ids: np.ndarray,
    pred_RTs: np.ndarray,
) -> list[tuple[int, int]]:
    """``(gt index, pred index)`` pairs of one frame.

    Args:
        gt_class_ids: ``(G,)``; gt_RTs: ``(G, 4, 4)`` sRT (the scale is the box diagonal).
        pred_class_ids: ``(P,)``; pred_RTs: ``(P, 4, 4)``.
    """
    pairs = []
    if not len(gt_class_ids) or not len(pred_class_ids):
        return pairs
    gt_t, pred_t = gt_RTs[:, :3, 3], pred_RTs[:, :3, 3]
    diag = np.cbrt(np.abs(np.linalg.det(gt_RTs[:, :3, :3])))
    for c in np.unique(gt_class_ids):
        g = np.flatnonzero(gt_class_ids == c)
        p = np.flatnonzero(pred_class_ids == c)
        if not len(p):
            continue
        d = np.linalg.norm(gt_t[g][:, None] - pred_t[p][None], axis=-1)
        far = d > 0.5 * diag[g][:, None]
        rows, cols = linear_sum_assignment(np.where(far, 1e6, d))
        pairs += [(int(g[r]), int(p[k])) for r, k in zip(rows, cols, strict=True) if not far[r, k]]
    return pairs


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    cos = np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _summary(rows: list[dict], objects: dict, with_ids: bool) -> dict:
    n = len(rows)
    m = [r for r in rows if r["matched"]]
    rot = np.array([r["rot"] for r in m])
    trans = np.array([r["trans"] for r in m])
    jit_r = [r["jitter_deg"] for r in m if r.get("jitter_deg") is not None]
    jit_t = [r["jitter_mm"] for r in m if r.get("jitter_mm") is not None]

    def pct(k: int) -> float | None:
        return round(100.0 * k / n, 2) if n else None

    def mean(v) -> float | None:
        return round(float(np.mean(v)), 3) if len(v) else None

    def median(v) -> float | None:
        return round(float(np.median(v)), 3) if len(v) else None

    out = {
        "objects": len(objects),
        "object_frames": n,
        "5deg5cm": pct(sum(r["rot"] <= 5 and r["trans"] <= 5 for r in m)),
        "rot_deg": mean(rot),
        "trans_cm": mean(trans),
        "rot_deg_median": median(rot),
        "trans_cm_median": median(trans),
        "iou25": pct(sum(r["iou"] > 0.25 for r in m)),
        "matched": pct(len(m)),
        "jitter_deg": mean(jit_r),
        "jitter_mm": mean(jit_t),
        "id_switches": None,
        "identity_kept": None,
        "no_switch": None,
    }
    if with_ids:
        out["id_switches"] = int(sum(o["switches"] for o in objects.values()))
        kept = [
            o["switches"] == 0 and o["matched"] >= KEPT_FRACTION * o["frames"]
            for o in objects.values()
        ]
        out["identity_kept"] = round(100.0 * np.mean(kept), 2) if kept else None
        found = [o["switches"] == 0 for o in objects.values() if o["matched"]]
        out["no_switch"] = round(100.0 * np.mean(found), 2) if found else None
    return out


class TrackingEvaluator:
    """Accumulate frames (in order within each sequence), then :meth:`evaluate`."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.rows: list[dict] = []  # one per ground-truth object-frame, its object's key
        self.objects: dict = {}  # (sequence, instance) -> frames, matched, switches, ...
        self._last: dict = {}  # (sequence, instance) -> (frame, track, R_err, axis, d_err)
        self.with_ids = True
        self.with_motion = False  # some record said which objects are moved

    def process(self, record: Mapping, sequence: str, frame: int) -> None:
        """Add one frame's result record (the NOCS keys, ``gt_instance_ids`` where given and
        ``pred_track_ids`` for a tracker's output)."""
        gt_cls = np.asarray(record["gt_class_ids"]).reshape(-1)
        G = len(gt_cls)
        gt_RTs = np.asarray(record["gt_RTs"], np.float64).reshape(G, 4, 4)
        gt_scales = np.asarray(record["gt_scales"], np.float64).reshape(G, 3)
        handles = np.asarray(record.get("gt_handle_visibility", np.ones(G)), int).reshape(-1)
        inst = np.asarray(record.get("gt_instance_ids", np.arange(G)), int).reshape(-1)
        moved = record.get("gt_moved")
        if moved is not None:
            self.with_motion = True
        moved = np.zeros(G, int) if moved is None else np.asarray(moved, int).reshape(-1)
        pred_cls = np.asarray(record["pred_class_ids"]).reshape(-1)
        P = len(pred_cls)
        pred_RTs = np.asarray(record["pred_RTs"], np.float64).reshape(P, 4, 4)
        pred_scales = np.asarray(record["pred_scales"], np.float64).reshape(P, 3)
        ids = record.get("pred_track_ids")
        if ids is None:
            self.with_ids = False
        pairs = dict(match_frame(gt_cls, gt_RTs, pred_cls, pred_RTs))
        for g in range(G):
            key = (sequence, int(inst[g]))
            obj = self.objects.setdefault(
                key,
                {"frames": 0, "matched": 0, "switches": 0, "track": None, "class": 0, "moved": 0},
            )
            obj["frames"] += 1
            obj["class"] = int(gt_cls[g])
            obj["moved"] |= int(moved[g])
            row = {"key": key, "class_id": int(gt_cls[g]), "matched": g in pairs}
            self.rows.append(row)
            if g not in pairs:
                continue
            p = pairs[g]
            sym = is_symmetric(int(gt_cls[g]), bool(handles[g]))
            a, b = pred_RTs[p : p + 1], gt_RTs[g : g + 1]
            row["rot"] = float(rotation_error_deg(a, b, np.array([sym]))[0])
            row["trans"] = float(translation_error_cm(a, b)[0])
            row["iou"] = float(
                np.nan_to_num(
                    symmetric_box_iou(a, pred_scales[p : p + 1], b, gt_scales[g : g + 1], [sym])[0]
                )
            )
            obj["matched"] += 1
            track = None if ids is None else int(np.asarray(ids).reshape(-1)[p])
            if track is not None:
                if obj["track"] is not None and obj["track"] != track:
                    obj["switches"] += 1
                obj["track"] = track
            Rg, Rp = remove_scale(b)[0], remove_scale(a)[0]
            E = Rg.T @ Rp
            d = Rg.T @ (a[0, :3, 3] - b[0, :3, 3])
            last = self._last.get(key)
            if last is not None and last[0] == frame - 1 and last[1] == track:
                _, _, E0, d0, sym0 = last
                if sym or sym0:
                    row["jitter_deg"] = _angle(E[:, 1], E0[:, 1])
                else:
                    row["jitter_deg"] = _angle_of(E @ E0.T)
                row["jitter_mm"] = float(np.linalg.norm(d - d0) * 1000)
            self._last[key] = (frame, track, E, d, sym)

    def evaluate(self) -> dict:
        """``{"metrics": ..., "sequences": {name: ...}, "classes": {name: ...}}`` and, where
        the records say which objects are moved, ``"motion": {"moved": ..., "at rest":
        ...}``; each a dict of the module docstring's metrics."""
        seqs: dict = defaultdict(list)
        classes: dict = defaultdict(list)
        for r in self.rows:
            seqs[r["key"][0]].append(r)
            classes[by_id(r["class_id"]).name].append(r)

        def objs(pred) -> dict:
            return {k: v for k, v in self.objects.items() if pred(k, v)}

        report = {
            "metrics": _summary(self.rows, self.objects, self.with_ids),
            "sequences": {
                s: _summary(rows, objs(lambda k, v, s=s: k[0] == s), self.with_ids)
                for s, rows in sorted(seqs.items())
            },
            "classes": {
                c: _summary(
                    rows, objs(lambda k, v, c=c: by_id(v["class"]).name == c), self.with_ids
                )
                for c, rows in sorted(classes.items(), key=lambda kv: by_name(kv[0]).id)
            },
        }
        if self.with_motion:
            report["motion"] = {}
            for name, flag in (("moved", 1), ("at rest", 0)):
                rows = [r for r in self.rows if self.objects[r["key"]]["moved"] == flag]
                which = objs(lambda k, v, flag=flag: v["moved"] == flag)
                report["motion"][name] = _summary(rows, which, self.with_ids)
        return report


def _angle_of(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def evaluate_records(records: Iterable[tuple[Mapping, str, int]]) -> dict:
    """:meth:`TrackingEvaluator.evaluate` of ``(record, sequence, frame)`` triples."""
    ev = TrackingEvaluator()
    for record, sequence, frame in records:
        ev.process(record, sequence, frame)
    return ev.evaluate()


def frame_key(image_path: str) -> tuple[str, int]:
    """``"<split>/<scene>/<frame>"`` -> ``(scene, frame)``."""
    parts = str(image_path).replace("\\", "/").split("/")
    try:
        return parts[-2], int(parts[-1].split("_")[0])
    except (IndexError, ValueError):
        from cass.errors import InputError

        raise InputError(f"image_path {image_path!r}: expected '<split>/<scene>/<frame>'") from None


def evaluate_folder(directory) -> dict:
    """Tracking metrics of a folder of per-frame result pickles (a tracker's, or
    ``cass infer``'s), the frames of each scene taken as one sequence in frame order."""
    from cass.evaluation.io import find_result_files, read_result_records

    items = []
    for path in find_result_files(directory):
        for record in read_result_records(path):
            items.append((*frame_key(record["image_path"]), record))
    items.sort(key=lambda x: (x[0], x[1]))
    return evaluate_records((r, s, f) for s, f, r in items)
