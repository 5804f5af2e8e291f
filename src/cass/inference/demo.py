"""The demo: the bundled model on freshly generated test scenes of unseen instances.

:func:`run_demo` generates a few frames of the ``test`` split (instances never seen in
training), runs the estimator with the builtin segmenter and with ground-truth masks,
and returns per-object errors, the NOCS metrics table and the overlay images' paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cass.evaluation.io import load_results
from cass.evaluation.object_errors import object_errors
from cass.inference.pipeline import Pipeline

__all__ = ["run_demo", "format_object_errors", "write_sheet"]


def format_object_errors(named_rows: list[tuple[str, list[dict]]]) -> str:
    """A plain-text table of :func:`~cass.evaluation.object_errors.object_errors` rows,
    one block per frame."""
    lines = [
        f"{'frame':18s} {'object':8s} {'IoU3D':>6s} {'rot(deg)':>9s} {'t(cm)':>7s} {'size(cm)':>9s}"
    ]
    for name, rows in named_rows:
        for r in rows:
            lines.append(
                f"{name:18s} {r['category']:8s} {r['iou'] * 100:6.1f} {r['rot_deg']:9.1f} "
                f"{r['trans_cm']:7.2f} {r['size_err_cm']:9.2f}"
            )
    return "\n".join(lines)


def write_sheet(path: Path, images: list[Path], columns: int = 2) -> None:
    """Tile PNG images (all of one size) into one JPEG, ``columns`` per row, atomically."""
    import cv2

    from cass.atomic import atomic_write_bytes

    tiles = [cv2.imread(str(p)) for p in images]
    if not tiles:
        return
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % columns)
    rows = [cv2.hconcat(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    ok, buf = cv2.imencode(".jpg", cv2.vconcat(rows), [cv2.IMWRITE_JPEG_QUALITY, 88])
    if ok:
        atomic_write_bytes(path, buf.tobytes())


def run_demo(
    out_dir: str | Path = "outputs/demo",
    frames: int = 4,
    seed: int = 2026,
    checkpoint: str | None = None,
    segmenters: tuple[str, ...] = ("builtin", "gt"),
    pipeline: Pipeline | None = None,
    device: str = "auto",
    progress: bool = True,
    end_network: str | Path | bool = True,
    votes: int | None = None,
    backend: str = "torch",
    onnx_dir: str | Path | None = None,
) -> dict:
    """Generate ``frames`` test frames and run the model on them with each segmenter and
    ``pipeline`` (default :class:`~cass.inference.pipeline.Pipeline()`); ``end_network``,
    ``votes``, ``backend`` and ``onnx_dir`` as for
    :meth:`~cass.inference.estimator.Estimator.from_checkpoint`.

    Returns:
        ``{segmenter: {"report": EvaluationReport, "objects": [(frame, rows)],
        "overlays": [paths], "sheet": the overlays tiled in one JPEG, "summary": infer
        summary}}``.
    """
    from cass.datasets.generate import GenerateConfig, generate
    from cass.evaluation.evaluator import evaluate
    from cass.inference.estimator import Estimator
    from cass.inference.run_split import infer_split
    from cass.inference.segmenters import make_segmenter

    out = Path(out_dir)
    data = out / "data"
    config = GenerateConfig(
        out=str(data), split="test", frames=frames, seed=seed, frames_per_scene=1
    )
    generate(config, progress=progress)
    estimator = Estimator.from_checkpoint(
        checkpoint,
        device=device,
        end_network=end_network,
        votes=votes,
        backend=backend,
        onnx_dir=onnx_dir,
    )
    runs = {}
    for spec in segmenters:
        name = spec.split(":")[0]
        folder = out / name
        summary = infer_split(
            estimator,
            data,
            "test",
            make_segmenter(spec, str(estimator.device), backend, onnx_dir),
            folder,
            pipeline=pipeline,
            overlays=frames,
            progress=progress,
            restart=True,  # the demo's own folder: results of other settings are replaced
        )
        results = list(load_results(folder / "results"))
        report = evaluate(results)
        report.write(folder / "report")
        named = [(Path(r.source).stem.replace("results_", ""), object_errors(r)) for r in results]
        overlays = sorted((folder / "overlays").glob("*.png"))
        sheet = folder / "overlays.jpg"
        write_sheet(sheet, overlays)
        runs[name] = {
            "report": report,
            "objects": named,
            "overlays": overlays,
            "sheet": sheet,
            "summary": summary,
        }
    return runs
