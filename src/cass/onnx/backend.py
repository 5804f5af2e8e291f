"""The ``onnx`` backend: an estimator's and a segmenter's networks run by onnxruntime.

:func:`use_onnx` swaps each network's forward call for its exported graph; everything
around the networks (crops, pooling of the votes, ICP, the shape fit's decoder, the
table, the boxes) stays as it is. Graphs come from a folder of :func:`export_onnx`
(``cass export --format onnx``), or, without one, from a cache that is filled on first use
(``$CASS_CACHE``, default ``~/.cache/cass``, then ``onnx/<kind>-<weights hash>``). A graph
exported from other weights than the network it would replace is refused.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from cass.errors import InputError
from cass.onnx.export import export_graph, read_record, weights_sha256
from cass.onnx.graphs import (
    POSE_OUTPUTS,
    SEGMENTER_OUTPUTS,
    Graph,
    category_graph,
    ends_graph,
    pose_graph,
    segmenter_graph,
)
from cass.onnx.runtime import OnnxGraph, require_onnxruntime

__all__ = ["BACKENDS", "apply_backend", "cache_root", "export_onnx", "use_onnx"]

BACKENDS = ("torch", "onnx")
EXPORT_FRAME = (480, 640)  # the frame size the segmenter is traced at (any size then runs)


def apply_backend(
    backend: str, onnx_dir: str | Path | None = None, estimator=None, segmenter=None
) -> None:
    """What ``from_checkpoint(backend=..., onnx_dir=...)`` of an estimator or a segmenter
    does: nothing for ``"torch"``, :func:`use_onnx` for ``"onnx"``; one clear line for
    another backend, or an ``onnx_dir`` without ``"onnx"``."""
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r}: expected one of {list(BACKENDS)}")
    if backend == "onnx":
        use_onnx(estimator=estimator, segmenter=segmenter, folder=onnx_dir)
    elif onnx_dir is not None:
        raise InputError(f"onnx_dir {onnx_dir}: only used with backend 'onnx'")


def cache_root() -> Path:
    """Where graphs exported on first use are kept: ``$CASS_CACHE/onnx`` or
    ``~/.cache/cass/onnx``."""
    return Path(os.environ.get("CASS_CACHE") or Path.home() / ".cache" / "cass") / "onnx"


class _Pose:
    """``Estimator.forward_votes`` from the pose graph."""

    def __init__(self, graph: OnnxGraph, votes: int):
        self.graph, self.votes = graph, votes

    def __call__(self, batch: dict, votes: int) -> dict:
        if votes != self.votes:
            raise InputError(
                f"{self.graph.record['path']}: exported for votes={self.votes}, asked {votes}"
            )
        outputs = self.graph(*(batch[k] for k in self.graph.inputs))
        return dict(zip(POSE_OUTPUTS, outputs, strict=True))


class _Heads:
    """``BuiltinSegmenter.forward`` from the segmenter graph: the heads by name."""

    def __init__(self, graph: OnnxGraph):
        self.graph = graph

    def __call__(self, x) -> dict:
        return dict(zip(SEGMENTER_OUTPUTS, self.graph(x), strict=True))


class _Single:
    """A one-output graph called like its module (``CategoryNet``, ``EndNet``)."""

    def __init__(self, graph: OnnxGraph):
        self.graph = graph

    def __call__(self, *tensors):
        return self.graph(*tensors)[0]


def _targets(estimator, segmenter) -> list[tuple[Graph, str, dict, Callable, str]]:
    """Each network of ``estimator`` and ``segmenter``: its graph, weights hash, record
    entries, how to attach its :class:`OnnxGraph`, and the device it runs on."""
    targets = []
    if estimator is not None:
        net, spec, votes = estimator.net, estimator.spec, estimator.votes
        if not hasattr(net, "predict_votes"):
            raise InputError(
                f"{estimator.source}: the ONNX backend exports CASS's pose network; this "
                f"model (method {net.cfg.method!r}) runs with the torch backend"
            )

        def attach_pose(g, est=estimator, votes=votes):
            est.forward_votes = _Pose(g, votes)

        graph = pose_graph(net, spec.crop_size, spec.n_points, votes)
        extra = {"source": estimator.source, "votes": votes}
        device = str(estimator.device)
        targets.append((graph, weights_sha256(net), extra, attach_pose, device))
        ends = estimator.end_network
        if ends is not None:

            def attach_ends(g, ends=ends):
                ends.forward = _Single(g)

            extra = {"source": ends.source}
            graph = ends_graph(ends.net)
            targets.append((graph, weights_sha256(ends.net), extra, attach_ends, device))
    if segmenter is not None:
        from cass.segmentation.inputs import input_size_for

        seg = getattr(segmenter, "segmenter", segmenter)  # a BuiltinFrameSegmenter's own

        def attach_heads(g, seg=seg):
            seg.forward = _Heads(g)

        graph = segmenter_graph(seg.net, *input_size_for(*EXPORT_FRAME, seg.input_cfg))
        device, extra = str(seg.device), {"source": seg.source}
        targets.append((graph, weights_sha256(seg.net), extra, attach_heads, device))
        if seg.category is not None:
            rescorer = seg.category

            def attach_category(g, rescorer=rescorer):
                rescorer.forward = _Single(g)

            net = rescorer.net
            graph = category_graph(net)
            targets.append((graph, weights_sha256(net), extra, attach_category, device))
    return targets


def export_onnx(folder: str | Path, estimator=None, segmenter=None) -> list[dict]:
    """Write the ONNX graph and record of every network of ``estimator`` (an
    :class:`~cass.inference.estimator.Estimator`: pose network, end network) and
    ``segmenter`` (a :class:`~cass.segmentation.BuiltinSegmenter`: 2D and category
    networks) to ``folder``; returns the records."""
    require_onnxruntime()  # each graph is checked against torch
    return [
        export_graph(graph, folder, weights, **extra)
        for graph, weights, extra, _, _ in _targets(estimator, segmenter)
    ]


def _cache_folder(graph: Graph, weights: str, extra: dict) -> Path:
    name = f"{graph.kind}-{weights[:16]}"
    if "votes" in extra:
        name += f"-votes{extra['votes']}"
    return cache_root() / name


def use_onnx(estimator=None, segmenter=None, folder: str | Path | None = None) -> None:
    """Run the networks of ``estimator`` and ``segmenter`` with onnxruntime from now on.

    Args:
        estimator: an :class:`~cass.inference.estimator.Estimator`, or None.
        segmenter: a :class:`~cass.segmentation.BuiltinSegmenter` (or the
            ``BuiltinFrameSegmenter`` of ``cass infer``), or None.
        folder: graphs written by :func:`export_onnx`; None: the cache
            (:func:`cache_root`), exporting there what is missing.

    Raises:
        InputError: onnxruntime is missing (naming the pip command), a graph is missing
            from ``folder``, damaged, or exported from other weights (naming both).
    """
    require_onnxruntime()
    ready = []  # every graph is checked before any is attached
    for graph, weights, extra, attach, device in _targets(estimator, segmenter):
        where = Path(folder) if folder is not None else _cache_folder(graph, weights, extra)
        if folder is None and not (where / f"{graph.kind}.json").is_file():
            export_graph(graph, where, weights, **extra)
        record = read_record(where, graph.kind)
        if record.get("weights_sha256") != weights:
            raise InputError(
                f"{record['path']} was exported from other weights ({record.get('source')}, "
                f"weights sha256 {str(record.get('weights_sha256'))[:12]}) than "
                f"{extra['source']} ({weights[:12]}); export this one with cass export "
                "--format onnx"
            )
        if "votes" in extra and record.get("votes") != extra["votes"]:
            raise InputError(
                f"{record['path']} votes at {record.get('votes')} points, this estimator at "
                f"{extra['votes']}; export with the same --votes"
            )
        ready.append((attach, OnnxGraph(record, device)))
    for attach, onnx_graph in ready:
        attach(onnx_graph)
    if estimator is not None:
        estimator.backend = "onnx"
    if segmenter is not None:
        getattr(segmenter, "segmenter", segmenter).backend = "onnx"
