"""The evaluation report: metrics, AP curves, JSON, a Markdown table and the AP plots.

JSON layout (:meth:`EvaluationReport.to_dict`; AP values in percent, ``null`` for a class
without ground truth, which is left out of ``"mean"``)::

    {
      "metrics": {"bottle": {"IoU25": .., "IoU50": .., "IoU75": .., "5deg2cm": ..,
                             "5deg5cm": .., "10deg2cm": .., "10deg5cm": .., "10deg10cm": ..},
                  ..., "mean": {...}},
      "iou_mode": "legacy" | "exact",
      "frames": n,
      "use_matches_for_pose": true, "shift_max": 10.0, "config": {...},
      "counts": {"gt": {"bottle": n, ...}, "pred": {...}},
      "curves": {"iou_thresholds": [0.0, ..., 1.0],        # fractions
                 "degree_thresholds": [0, ..., 60],         # degrees
                 "shift_thresholds": [0.0, ..., 10.0],      # cm
                 "iou": {"bottle": [..], ..., "mean": [..]},          # AP vs IoU
                 "rotation": {...},      # AP vs degrees, translation unconstrained (100 cm)
                 "translation": {...}},  # AP vs cm, rotation unconstrained (360 degrees)
      "reconstruction": null | {"bottle": {"CD": .., "CD_unsquared": .., "EMD": ..,
                                           "pairs": n}, ..., "mean": {...}},
      "units": {...}
    }

Reconstruction units: ``CD`` in 1e-3 m^2 (the "x1e-3" number papers print),
``CD_unsquared`` and ``EMD`` in cm.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["METRICS", "EvaluationReport", "write_text_atomic"]

#: Permissions of written files (temporary files are created private).
FILE_MODE = 0o644

#: Reported metrics: name -> ("iou", threshold) or ("pose", degrees, cm).
METRICS: dict[str, tuple] = {
    "IoU25": ("iou", 0.25),
    "IoU50": ("iou", 0.5),
    "IoU75": ("iou", 0.75),
    "5deg2cm": ("pose", 5, 2),
    "5deg5cm": ("pose", 5, 5),
    "10deg2cm": ("pose", 10, 2),
    "10deg5cm": ("pose", 10, 5),
    "10deg10cm": ("pose", 10, 10),
}
_HEADERS = {
    "IoU25": "IoU25",
    "IoU50": "IoU50",
    "IoU75": "IoU75",
    "5deg2cm": "5°2cm",
    "5deg5cm": "5°5cm",
    "10deg2cm": "10°2cm",
    "10deg5cm": "10°5cm",
    "10deg10cm": "10°10cm",
}
_UNITS = {
    "metrics": "average precision in percent",
    "CD": "1e-3 m^2 (sum of the two mean squared nearest-neighbour distances, x1e-3)",
    "CD_unsquared": "cm (sum of the two mean nearest-neighbour distances)",
    "EMD": "cm (mean matched distance of the optimal one-to-one assignment)",
}
_COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:pink", "tab:olive", "tab:purple"]


def _pct(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x) * 100.0


def _pct_list(values: np.ndarray) -> list | None:
    if not np.all(np.isfinite(values)):
        return None
    return [float(v) * 100.0 for v in values]


@dataclass
class EvaluationReport:
    """Result of :meth:`cass.evaluation.NocsEvaluator.evaluate`.

    Attributes:
        config: the evaluation settings (a dict of :class:`EvaluationConfig` fields).
        frames: number of frames evaluated.
        class_names: ``(C,)`` category names, the row order of the AP arrays.
        iou_thresholds: ``(T,)`` IoU thresholds (fractions).
        degree_thresholds: ``(D,)`` rotation thresholds in degrees; the last is the 360
            sentinel ("any rotation").
        shift_thresholds: ``(S,)`` translation thresholds in cm; the last is the 100 cm
            sentinel ("any translation").
        iou_ap: ``(C, T)`` AP fractions; NaN rows for classes without ground truth.
        pose_ap: ``(C, D, S)`` AP fractions; NaN for classes without ground truth.
        gt_counts: ground-truth instances per class name.
        pred_counts: predictions per class name.
        reconstruction: per class name ``{"CD", "CD_unsquared", "EMD", "pairs"}`` in SI
            units (m^2, m, m), or None when the records carried no clouds.
    """

    config: dict
    frames: int
    class_names: tuple
    iou_thresholds: np.ndarray
    degree_thresholds: np.ndarray
    shift_thresholds: np.ndarray
    iou_ap: np.ndarray
    pose_ap: np.ndarray
    gt_counts: dict
    pred_counts: dict
    reconstruction: dict | None = None

    # -- numbers --------------------------------------------------------------------------

    @property
    def iou_mode(self) -> str:
        """The IoU mode the numbers were computed with."""
        return self.config["iou_mode"]

    @property
    def present(self) -> np.ndarray:
        """``(C,)`` bool: classes that have ground truth (and enter the mean)."""
        return np.array([self.gt_counts[n] > 0 for n in self.class_names], dtype=bool)

    @property
    def mean_iou_ap(self) -> np.ndarray:
        """``(T,)`` mean IoU AP over the classes with ground truth (NaN if none)."""
        if not self.present.any():
            return np.full(self.iou_ap.shape[1:], np.nan)
        return np.mean(self.iou_ap[self.present], axis=0)

    @property
    def mean_pose_ap(self) -> np.ndarray:
        """``(D, S)`` mean pose AP over the classes with ground truth (NaN if none)."""
        if not self.present.any():
            return np.full(self.pose_ap.shape[1:], np.nan)
        return np.mean(self.pose_ap[self.present], axis=0)

    def _value(self, name: str, iou_row: np.ndarray, pose_grid: np.ndarray) -> float:
        spec = METRICS[name]
        if spec[0] == "iou":
            return iou_row[_index(self.iou_thresholds, spec[1])]
        d = _index(self.degree_thresholds, spec[1])
        s = _index(self.shift_thresholds, spec[2])
        return pose_grid[d, s]

    def _row(self, iou_row: np.ndarray, pose_grid: np.ndarray) -> dict | None:
        if not np.isfinite(iou_row).all():
            return None
        return {name: _pct(self._value(name, iou_row, pose_grid)) for name in METRICS}

    @property
    def metrics(self) -> dict:
        """``{class name | "mean": {metric: AP percent} | None}``."""
        out = {
            name: self._row(self.iou_ap[k], self.pose_ap[k])
            for k, name in enumerate(self.class_names)
        }
        out["mean"] = self._row(self.mean_iou_ap, self.mean_pose_ap)
        return out

    def curves(self) -> dict:
        """AP curves in percent (see the module docstring for the layout)."""
        rows = {name: k for k, name in enumerate(self.class_names)}
        iou = {n: _pct_list(self.iou_ap[k]) for n, k in rows.items()}
        rot = {n: _pct_list(self.pose_ap[k, :-1, -1]) for n, k in rows.items()}
        trans = {n: _pct_list(self.pose_ap[k, -1, :-1]) for n, k in rows.items()}
        iou["mean"] = _pct_list(self.mean_iou_ap)
        rot["mean"] = _pct_list(self.mean_pose_ap[:-1, -1])
        trans["mean"] = _pct_list(self.mean_pose_ap[-1, :-1])
        return {
            "iou_thresholds": [float(v) for v in self.iou_thresholds],
            "degree_thresholds": [float(v) for v in self.degree_thresholds[:-1]],
            "shift_thresholds": [float(v) for v in self.shift_thresholds[:-1]],
            "iou": iou,
            "rotation": rot,
            "translation": trans,
        }

    def reconstruction_table(self) -> dict | None:
        """Reconstruction metrics in report units (CD x1e-3, cm), with a ``"mean"`` row."""
        if not self.reconstruction:
            return None
        out = {}
        for name in self.class_names:
            r = self.reconstruction.get(name)
            out[name] = None if r is None else _recon_units(r)
        rows = [v for v in out.values() if v is not None]
        out["mean"] = {
            key: float(np.mean([r[key] for r in rows])) for key in ("CD", "CD_unsquared", "EMD")
        }
        out["mean"]["pairs"] = int(sum(r["pairs"] for r in rows))
        return out

    def to_dict(self) -> dict:
        """A JSON-serialisable dict (no NaN: absent values are None)."""
        return {
            "metrics": self.metrics,
            "iou_mode": self.iou_mode,
            "frames": int(self.frames),
            "use_matches_for_pose": bool(self.config["use_matches_for_pose"]),
            "shift_max": float(self.config["shift_max"]),
            "config": dict(self.config),
            "counts": {"gt": dict(self.gt_counts), "pred": dict(self.pred_counts)},
            "curves": self.curves(),
            "reconstruction": self.reconstruction_table(),
            "units": dict(_UNITS),
        }

    # -- text -----------------------------------------------------------------------------

    def markdown(self) -> str:
        """The report as Markdown: settings, the AP table as papers print it, reconstruction."""
        cfg = self.config
        mode_note = {
            "legacy": "legacy (the published NOCS reference computation, comparable with papers)",
            "exact": "exact (true IoU of the camera-frame axis-aligned boxes)",
        }[self.iou_mode]
        pose_note = (
            f"only among predictions and ground truths matched at 3D IoU "
            f"{cfg['iou_pose_threshold']:g}"
            if cfg["use_matches_for_pose"]
            else "among all predictions and ground truths of the class"
        )
        lines = [
            "# NOCS evaluation",
            "",
            f"- Frames: {self.frames}",
            f"- 3D IoU mode: {mode_note}",
            f"- Pose matching: {pose_note}",
            f"- Grids: IoU 0-1 step 0.01; rotation 0-{cfg['degree_max']}° step 1°; "
            f"translation 0-{cfg['shift_max']:g} cm step 0.5 cm",
            "- Values: average precision (%); the mean is over the classes with ground truth.",
            "",
        ]
        metrics = self.metrics
        head = ["category", "#gt", "#pred"] + [_HEADERS[m] for m in METRICS]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|")
        for name in self.class_names:
            lines.append(_md_row(name, self.gt_counts[name], self.pred_counts[name], metrics[name]))
        lines.append(
            _md_row(
                "**mean**",
                sum(self.gt_counts.values()),
                sum(self.pred_counts.values()),
                metrics["mean"],
                bold=True,
            )
        )
        recon = self.reconstruction_table()
        if recon:
            lines += [
                "",
                "## Shape reconstruction",
                "",
                "Each reconstruction against the canonical cloud of the ground truth it matched "
                f"at 3D IoU {cfg['iou_pose_threshold']:g}.",
                "",
                "| category | pairs | CD (×10⁻³) | CD unsquared (cm) | EMD (cm) |",
                "|---|---:|---:|---:|---:|",
            ]
            for name in list(self.class_names) + ["mean"]:
                r = recon[name]
                label = "**mean**" if name == "mean" else name
                if r is None:
                    lines.append(f"| {label} | 0 | n/a | n/a | n/a |")
                else:
                    lines.append(
                        f"| {label} | {r['pairs']} | {r['CD']:.2f} | {r['CD_unsquared']:.2f} "
                        f"| {r['EMD']:.2f} |"
                    )
        return "\n".join(lines) + "\n"

    # -- files ----------------------------------------------------------------------------

    def write_json(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_dict` as JSON (atomically)."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        return write_text_atomic(path, text + "\n")

    def plot(self, path: str | os.PathLike) -> Path:
        """Save the three AP panels (vs 3D IoU, rotation, translation) as a PNG.

        Each panel shows one line per category with ground truth and the mean (dashed), as
        in the CASS paper's results figure.
        """
        # A bare Figure renders with the Agg canvas and leaves pyplot's state alone.
        from matplotlib.figure import Figure

        curves = self.curves()
        fig = Figure(figsize=(13, 4.4))
        axes = fig.subplots(1, 3, sharey=True)
        panels = [
            (
                "3D IoU",
                "IoU threshold (%)",
                [100 * v for v in curves["iou_thresholds"]],
                curves["iou"],
                (0, 100),
                [0, 25, 50, 75, 100],
            ),
            (
                "Rotation (any translation)",
                "rotation threshold (°)",
                curves["degree_thresholds"],
                curves["rotation"],
                (0, curves["degree_thresholds"][-1]),
                None,
            ),
            (
                "Translation (any rotation)",
                "translation threshold (cm)",
                curves["shift_thresholds"],
                curves["translation"],
                (0, curves["shift_thresholds"][-1]),
                None,
            ),
        ]
        for ax, (title, xlabel, xs, series, xlim, ticks) in zip(axes, panels, strict=True):
            for k, name in enumerate(self.class_names):
                if series[name] is not None:
                    ax.plot(xs, series[name], color=_COLORS[k % len(_COLORS)], lw=1.6, label=name)
            if series["mean"] is not None:
                ax.plot(xs, series["mean"], color="black", ls="--", lw=2.0, label="mean")
            ax.set_title(title, fontsize=12)
            ax.set_xlabel(xlabel)
            ax.set_xlim(*xlim)
            ax.set_ylim(0, 100)
            if ticks:
                ax.set_xticks(ticks)
            ax.grid(True, alpha=0.35)
        axes[0].set_ylabel("average precision (%)")
        axes[-1].legend(loc="lower right", fontsize=9, framealpha=0.9)
        fig.suptitle(
            f"NOCS AP vs threshold — {self.frames} frames, IoU mode: {self.iou_mode}",
            fontsize=12,
        )
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".png")
        os.close(fd)
        try:
            fig.savefig(tmp, dpi=130, format="png")
            os.chmod(tmp, FILE_MODE)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write ``report.md``, ``metrics.json`` and ``ap_curves.png`` into ``out_dir``.

        Returns:
            ``{"markdown": path, "json": path, "plot": path}``.
        """
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        return {
            "markdown": write_text_atomic(out_dir / "report.md", self.markdown()),
            "json": self.write_json(out_dir / "metrics.json"),
            "plot": self.plot(out_dir / "ap_curves.png"),
        }


def _index(grid: np.ndarray, value: float) -> int:
    hits = np.flatnonzero(grid == value)
    if len(hits) == 0:
        raise KeyError(f"threshold {value} is not on the evaluation grid")
    return int(hits[0])


def _recon_units(r: dict) -> dict:
    return {
        "CD": r["CD"] * 1e3,
        "CD_unsquared": r["CD_unsquared"] * 100.0,
        "EMD": r["EMD"] * 100.0,
        "pairs": int(r["pairs"]),
    }


def _md_row(name: str, n_gt: int, n_pred: int, values: dict | None, bold: bool = False) -> str:
    if values is None:
        cells = ["n/a"] * len(METRICS)
    else:
        cells = []
        for m in METRICS:
            v = values[m]
            text = "n/a" if v is None or math.isnan(v) else f"{v:.1f}"
            cells.append(f"**{text}**" if bold else text)
    return "| " + " | ".join([name, str(n_gt), str(n_pred)] + cells) + " |"


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
