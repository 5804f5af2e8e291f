"""Scalar logs a person can plot: a CSV per run and a PNG of the loss curves per stage."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from cass.atomic import atomic_write, atomic_write_text

__all__ = ["ScalarLog"]


class ScalarLog:
    """Append-only CSV of ``(stage, iteration, step, name, value)`` rows.

    Rows are kept in memory and the file is rewritten atomically on :meth:`flush`, so an
    interrupted run never leaves half a line; a resumed run reloads the earlier rows and
    drops those past the checkpoint it resumes from.
    """

    HEADER = ("stage", "iteration", "step", "name", "value")

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.rows: list[tuple[int, int, int, str, float]] = []
        if self.path.is_file():
            with open(self.path, newline="") as f:
                for row in csv.DictReader(f):
                    self.rows.append(
                        (
                            int(row["stage"]),
                            int(row["iteration"]),
                            int(row["step"]),
                            row["name"],
                            float(row["value"]),
                        )
                    )

    def truncate(self, step: int) -> None:
        """Forget rows logged after global ``step`` (the state a resume starts from)."""
        self.rows = [r for r in self.rows if r[2] <= step]

    def add(self, stage: int, iteration: int, step: int, values: dict[str, float]) -> None:
        for name, value in values.items():
            self.rows.append((stage, iteration, step, name, float(value)))

    def flush(self) -> None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(self.HEADER)
        w.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())

    def plot_stage(self, stage: int, path: str | Path) -> None:
        """PNG of every scalar of ``stage`` against the iteration (one panel per name)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        series: dict[str, tuple[list, list]] = {}
        for s, it, _, name, value in self.rows:
            if s == stage:
                xs, ys = series.setdefault(name, ([], []))
                xs.append(it)
                ys.append(value)
        if not series:
            return
        names = sorted(series)
        cols = min(3, len(names))
        rows = -(-len(names) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.2 * rows), squeeze=False)
        for ax, name in zip(axes.ravel(), names, strict=False):
            xs, ys = series[name]
            ax.plot(xs, ys, lw=1.2)
            ax.set_title(name)
            ax.set_xlabel("iteration")
            if name.startswith(("loss", "cd", "pose", "kl")) and min(ys) > 0:
                ax.set_yscale("log")
            ax.grid(alpha=0.3)
        for ax in axes.ravel()[len(names) :]:
            ax.axis("off")
        fig.suptitle(f"stage {stage}")
        fig.tight_layout()
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=90))
        plt.close(fig)
