"""What the estimator does after the network, as one value: refine, shape, score, table, box,
ends.

A :class:`Pipeline` is the six post-network options of
:meth:`~cass.inference.estimator.Estimator.predict`, checked when it is made. The
commands build one from ``--refine``, ``--shape``, ``--score``, ``--table``, ``--box`` and
``--ends``
(:meth:`Pipeline.from_args`); :func:`~cass.inference.run_split.infer_split` records it in
its settings, so results of one pipeline are never mixed with another's.

``Pipeline()`` is the default pipeline; :meth:`Pipeline.paper` is the network as the CASS
paper scores it, and :meth:`Pipeline.network` the network ranked by its own confidence.
The commands' ``--score auto`` (their default) ranks precomputed Mask R-CNN detections by
their own scores, as the REAL275 protocol does, and everything else by the joint score
(:func:`auto_score`); re-ranking precomputed detections warns (:class:`ProtocolWarning`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from cass.categories import by_name
from cass.errors import InputError
from cass.inference.table import TABLE_MODES

__all__ = [
    "Pipeline",
    "PIPELINE_REVISION",
    "REFINE_MODES",
    "REFINE_HELP",
    "auto_refine",
    "SCORE_MODES",
    "SCORE_HELP",
    "auto_score",
    "ProtocolWarning",
    "TABLE_MODES",
    "TABLE_HELP",
    "BOX_MODES",
    "BOX_HELP",
    "BOX_NEAR_M",
    "BOX_PERCENTILE",
    "parse_refine",
    "SHAPE_MODES",
    "SHAPE_HELP",
    "parse_shape",
    "auto_shape",
    "SHAPE_FIT_CATEGORIES",
    "ENDS_MODES",
    "ENDS_HELP",
]

# Raised whenever the same options start to give other results, so that `cass infer` does
# not mix results made before with new ones (2: table="snap" checks lying objects' ends;
# 3: ICP keeps the translation along the direction it hardly constrains, ICP_LOCK_WEAK;
# 4: table="snap" turns a standing mug to face the handle its depth shows; 5: and a lying
# mug, after choosing its end; 6: the dense head's pose is its pooled votes,
# model.vote_radius, which changes a checkpoint's output without changing its file;
# 7: a lying mug's end is also chosen by the room the depth leaves, table.free_space;
# 8: shape="auto" fits cameras' and laptops' codes and poses to their depth, shape_fit;
# 9: ends="auto" asks the end network which end lying bottles, cans and mugs lie on;
# 10: the builtin segmenter names and scores objects with its category network;
# 11: the shape fit takes 20 steps of 128 template points;
# 12: the table's RANSAC scores its planes on a subset of the ring's points first).
PIPELINE_REVISION = 12

REFINE_MODES = ("none", "icp", "icp-scale")
REFINE_HELP = (
    "ICP refinement against the observed points: 'icp' (rotation and translation) or "
    "'icp-scale' (also scale), for every object or, as 'icp:laptop,bottle', for those "
    "categories only; 'none'; default 'auto': icp:laptop for a model that has laptops, "
    "else none"
)

SHAPE_MODES = ("network", "fit")
# the categories where the fit helps; fitting every object costs APs (bottles: the end check
# then picks other ends for a few lying ones) and time (measured: docs/results.md, Design
# choices)
SHAPE_FIT_CATEGORIES = ("camera", "laptop")
SHAPE_HELP = (
    "'fit': move each reconstruction's code in the shape space, and its pose, until the "
    "posed cloud passes through the object's depth points (cass.inference.shape_fit), for "
    "every object or, as 'fit:laptop', for those categories only; 'network': the RGB-D "
    "encoder's reconstruction as it is (faster by about 100 ms per camera or laptop); default "
    "'auto': fit:" + ",".join(SHAPE_FIT_CATEGORIES) + " (those of them the model has), else network"
)

SCORE_MODES = ("joint", "detection")
SCORE_HELP = (
    "what each object's score is: 'joint', the detection score times the pose head's "
    "confidence, which ranks good poses first; 'detection', the segmenter's score alone, as "
    "the CASS paper's evaluation and the REAL275 protocol rank; default 'auto': detection "
    "with --segmenter precomputed:... (the protocol), else joint"
)


class ProtocolWarning(UserWarning):
    """Precomputed detections (the REAL275 protocol's) re-ranked by another score."""


def auto_score(segmenter: str) -> str:
    """What ``score="auto"`` means with a segmenter named ``segmenter`` (its ``name``, or
    the kind of a ``--segmenter`` spec): ``"detection"`` for ``"precomputed"`` Mask R-CNN
    results, which the REAL275 protocol ranks by the detector's score, else ``"joint"``."""
    return "detection" if segmenter == "precomputed" else "joint"


TABLE_HELP = (
    "'snap' (default): find the table plane in the depth around the objects and turn each "
    "object that rests on it by the least that makes it stand (or lie) exactly on it, "
    "keeping the network's yaw; a lying bottle or can is also turned end over end when "
    "ICP fits its reconstruction to the depth better that way, a lying mug likewise about "
    "its own x axis (without ICP), and a mug about its axis to face the handle its depth "
    "shows; 'level': the rest pose alone; 'none': the network's rotation as it is"
)

ENDS_MODES = ("network", "depth")
ENDS_HELP = (
    "how table='snap' tells which end a lying bottle, can or mug lies on: 'network', the "
    "end network (cass.ends; the bundled one, or --end-network of predict, infer and demo) reads "
    "the colours and shape of its depth points in the pose's frame; 'depth', whichever end "
    "its reconstruction fits the depth better (cass.inference.table.choose_end, "
    "choose_mug_end); default 'auto': network when the estimator has one, else depth"
)

BOX_MODES = ("grow", "recon")
# both chosen on val frames with benchmarks/box_sweep.py (docs/results.md, Design choices)
BOX_PERCENTILE = 1.0  # the observed points' extent, robust to stray pixels at mask edges
BOX_NEAR_M = 0.04  # only points this close to the reconstruction grow the box: a mask that
# leaks onto the background or a neighbour must not
BOX_HELP = (
    "'grow' (default): the box of the reconstruction, grown along each object axis to hold "
    f"the observed depth points within {BOX_NEAR_M * 100:g} cm of the reconstruction "
    f"(between their percentiles {BOX_PERCENTILE:g} and {100 - BOX_PERCENTILE:g}); 'recon': the "
    "reconstruction's box alone, as in the CASS paper"
)


def _parse_spec(
    option: str, spec: str, modes: Sequence[str], categories: Sequence[str] | None
) -> tuple[str, frozenset[int] | None]:
    """``MODE`` or ``MODE:cat1,cat2`` -> ``(mode, class ids or None)``; ``modes[0]`` is the
    mode that does nothing, so it takes no categories (``modes[1]`` is the example)."""
    mode, sep, names = str(spec).partition(":")
    if mode not in modes:
        raise InputError(f"{option} {spec!r}: expected one of {list(modes)}[:categories]")
    if not sep:
        return mode, None
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    if mode == modes[0] or not wanted:
        raise InputError(f"{option} {spec!r}: give '{modes[1]}:cat1,cat2' (a mode and categories)")
    if categories is None:
        return mode, None
    unknown = [n for n in wanted if n not in categories]
    if unknown:
        raise InputError(
            f"{option} {spec!r}: unknown category {unknown[0]!r}; the model's are "
            f"{', '.join(categories)}"
        )
    return mode, frozenset(by_name(n).id for n in wanted)


def parse_refine(
    spec: str, categories: Sequence[str] | None = None
) -> tuple[str, frozenset[int] | None]:
    """Split a refinement spec ``MODE`` or ``MODE:cat1,cat2`` into the mode and class ids.

    Args:
        spec: ``none``, ``icp`` or ``icp-scale``, optionally followed by ``:`` and a
            comma-separated list of category names.
        categories: the model's category names; ``None`` checks the spec's form only
            (its class ids are then ``None``).

    Returns:
        ``(mode, class_ids)``: the NOCS class ids of the named categories, ``None`` when
        every object is refined.

    Raises:
        InputError: on an unknown mode or category, or an empty list.
    """
    return _parse_spec("refine", spec, REFINE_MODES, categories)


def parse_shape(
    spec: str, categories: Sequence[str] | None = None
) -> tuple[str, frozenset[int] | None]:
    """Split a shape spec ``network``, ``fit`` or ``fit:cat1,cat2`` into the mode and class
    ids, as :func:`parse_refine` does."""
    return _parse_spec("shape", spec, SHAPE_MODES, categories)


def auto_refine(categories: Sequence[str]) -> str:
    """What ``refine="auto"`` means for a model of ``categories``: ICP on laptops
    (``"icp:laptop"``, with the hinge lock) when it has them, else ``"none"``. Laptops are
    the one class where ICP helps (measured: docs/results.md, Design choices)."""
    return "icp:laptop" if "laptop" in categories else "none"


def auto_shape(categories: Sequence[str]) -> str:
    """What ``shape="auto"`` means for a model of ``categories``: the fit for those of
    :data:`SHAPE_FIT_CATEGORIES` it has (``"fit:camera,laptop"``), else ``"network"``."""
    fitted = [c for c in SHAPE_FIT_CATEGORIES if c in categories]
    return "fit:" + ",".join(fitted) if fitted else "network"


@dataclass(frozen=True)
class Pipeline:
    """The steps after the network; the defaults are the validated pipeline.

    Attributes:
        refine: ``"auto"`` (:func:`auto_refine`, ``Estimator.auto_refine``), ``"none"``,
            ``"icp"`` or ``"icp-scale"``, optionally for some categories only:
            ``"icp:laptop,bottle"`` (:func:`parse_refine`; the categories are checked
            against a model by ``Estimator.resolve``).
        score: ``"joint"``: the detection score times the pose head's confidence;
            ``"detection"``: the detection score alone (:data:`SCORE_HELP`); ``"auto"``:
            :func:`auto_score` of the segmenter (:meth:`for_segmenter`; ``"joint"`` where
            none is known, as for detections given to ``Estimator.predict``).
        table: ``"snap"``, ``"level"`` or ``"none"`` (:data:`TABLE_HELP`).
        box: ``"grow"`` or ``"recon"`` (:data:`BOX_HELP`).
        shape: ``"auto"`` (:func:`auto_shape`), ``"network"`` or ``"fit"``, optionally for
            some categories only (:data:`SHAPE_HELP`, :func:`parse_shape`). It runs after
            ``refine``, before ``table``.
        ends: ``"auto"`` (``"network"`` when the estimator has an end network, else
            ``"depth"``), ``"network"`` or ``"depth"`` (:data:`ENDS_HELP`); only with
            ``table="snap"``.

    Raises:
        InputError: on a mode that does not exist, naming the option.
    """

    refine: str = "auto"
    score: str = "joint"
    table: str = "snap"
    box: str = "grow"
    shape: str = "auto"  # after the four first, so that they keep their positions
    ends: str = "auto"

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("score", self.score, ("auto", *SCORE_MODES)),
            ("table", self.table, TABLE_MODES),
            ("box", self.box, BOX_MODES),
            ("ends", self.ends, ("auto", *ENDS_MODES)),
        ):
            if value not in allowed:
                raise InputError(f"{name}={value!r}: expected one of {list(allowed)}")
        if self.refine != "auto":
            parse_refine(self.refine)  # the categories are checked against a model later
        if self.shape != "auto":
            parse_shape(self.shape)

    @classmethod
    def paper(cls) -> Pipeline:
        """The network as the CASS paper scores it: ranked by the detection score, no
        refinement, no shape fit, no table step and the reconstruction's own box."""
        return cls(refine="none", shape="network", score="detection", table="none", box="recon")

    @classmethod
    def network(cls) -> Pipeline:
        """The network alone, ranked by its pose confidence (the joint score)."""
        return cls(refine="none", shape="network", table="none", box="recon")

    @classmethod
    def from_args(cls, args) -> Pipeline:
        """From the ``--refine``, ``--shape``, ``--score``, ``--table``, ``--box`` and
        ``--ends`` of a command."""
        return cls(
            refine=args.refine,
            shape=args.shape,
            score=args.score,
            table=args.table,
            box=args.box,
            ends=args.ends,
        )

    def for_segmenter(self, segmenter: str) -> Pipeline:
        """This pipeline with ``score="auto"`` replaced by :func:`auto_score` of
        ``segmenter`` (a segmenter's ``name``: ``"gt"``, ``"builtin"``, ``"precomputed"``)."""
        if self.score != "auto":
            return self
        return self.replace(score=auto_score(segmenter))

    def replace(self, **changes: str) -> Pipeline:
        """A copy with some options changed, e.g. ``Pipeline().replace(table="level")``."""
        return dataclasses.replace(self, **changes)

    def settings(self) -> dict[str, str]:
        """``{"refine": ..., "score": ..., "table": ..., "box": ..., "shape": ..., "ends":
        ...}`` (JSON-ready)."""
        return dataclasses.asdict(self)
