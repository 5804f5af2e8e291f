"""Markdown tables of a tracking report (:func:`cass.tracking.run.track_split`)."""

from __future__ import annotations

__all__ = ["markdown", "COLUMNS"]

COLUMNS = (
    ("5deg5cm", "5°5cm %"),
    ("rot_deg", "rot °"),
    ("trans_cm", "trans cm"),
    ("iou25", "IoU25 %"),
    ("matched", "found %"),
    ("id_switches", "ID switches"),
    ("identity_kept", "ID kept %"),
    ("no_switch", "no switch %"),
    ("jitter_deg", "jitter °"),
    ("jitter_mm", "jitter mm"),
)


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def _table(title: str, rows: dict, extra=()) -> list[str]:
    cols = (*COLUMNS, *extra)
    lines = [
        f"| {title} | objects | " + " | ".join(h for _, h in cols) + " |",
        "|---|---:|" + "---:|" * len(cols),
    ]
    for name, m in rows.items():
        lines.append(
            f"| {name} | {m['objects']} | " + " | ".join(_cell(m.get(k)) for k, _ in cols) + " |"
        )
    return lines


def markdown(report: dict) -> str:
    """The report's overall, per-class and per-sequence tables (and moved against at rest,
    where the report has them)."""
    m = report["metrics"]
    fps = (("frames_per_second", "frames/s"),)
    lines = ["# Tracking", ""]
    lines += _table("all", {"all": m}, fps)
    lines += ["", "## Per class", ""]
    lines += _table("class", report.get("classes", {}))
    if report.get("motion"):
        lines += ["", "## Moved objects and objects at rest", ""]
        lines += _table("objects", report["motion"])
    lines += ["", "## Per sequence", ""]
    lines += _table("sequence", report.get("sequences", {}), fps)
    return "\n".join(lines) + "\n"
