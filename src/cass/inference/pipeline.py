"""What the estimator does after the network, as one value: refine, score, table, box.

A :class:`Pipeline` is the four post-network options of
:meth:`~cass.inference.estimator.Estimator.predict`, checked when it is made. The
commands build one from ``--refine``, ``--score``, ``--table`` and ``--box``
(:meth:`Pipeline.from_args`); :func:`~cass.inference.run_split.infer_split` records it in
its settings, so results of one pipeline are never mixed with another's.

``Pipeline()`` is the default pipeline; :meth:`Pipeline.paper` is the network as the CASS
paper scores it, and :meth:`Pipeline.network` the network ranked by its own confidence.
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
    "TABLE_MODES",
    "TABLE_HELP",
    "BOX_MODES",
    "BOX_HELP",
    "BOX_NEAR_M",
    "BOX_PERCENTILE",
    "parse_refine",
]

# Raised whenever the same options start to give other results, so that `cass infer` does
# not mix results made before with new ones (2: table="snap" checks lying objects' ends;
# 3: ICP keeps the translation along the direction it hardly constrains, ICP_LOCK_WEAK;
# 4: table="snap" turns a standing mug to face the handle its depth shows; 5: and a lying
# mug, after choosing its end; 6: the dense head's pose is its pooled votes,
# model.vote_radius, which changes a checkpoint's output without changing its file;
# 7: a lying mug's end is also chosen by the room the depth leaves, table.free_space).
PIPELINE_REVISION = 7

REFINE_MODES = ("none", "icp", "icp-scale")
REFINE_HELP = (
    "ICP refinement against the observed points: 'icp' (rotation and translation) or "
    "'icp-scale' (also scale), for every object or, as 'icp:laptop,bottle', for those "
    "categories only; 'none'; default 'auto': icp:laptop for a model that has laptops, "
    "else none"
)

SCORE_MODES = ("joint", "detection")
SCORE_HELP = (
    "what each object's score is: 'joint' (default), the detection score times the pose "
    "head's confidence, which ranks good poses first; 'detection', the segmenter's score "
    "alone, as the CASS paper's evaluation ranks"
)

TABLE_HELP = (
    "'snap' (default): find the table plane in the depth around the objects and turn each "
    "object that rests on it by the least that makes it stand (or lie) exactly on it, "
    "keeping the network's yaw; a lying bottle or can is also turned end over end when "
    "ICP fits its reconstruction to the depth better that way, a lying mug likewise about "
    "its own x axis (without ICP), and a mug about its axis to face the handle its depth "
    "shows; 'level': the rest pose alone; 'none': the network's rotation as it is"
)

BOX_MODES = ("grow", "recon")
# Chosen on 300 val frames among 1 / 2 / 5 % and 1 / 2 / 4 / 6 cm (README, "Measured").
BOX_PERCENTILE = 1.0  # the observed points' extent, robust to stray pixels at mask edges
BOX_NEAR_M = 0.04  # only points this close to the reconstruction grow the box: a mask that
# leaks onto the background or a neighbour must not
BOX_HELP = (
    "'grow' (default): the box of the reconstruction, grown along each object axis to hold "
    f"the observed depth points within {BOX_NEAR_M * 100:g} cm of the reconstruction "
    f"(between their percentiles {BOX_PERCENTILE:g} and {100 - BOX_PERCENTILE:g}); 'recon': the "
    "reconstruction's box alone, as in the CASS paper"
)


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
    mode, sep, names = str(spec).partition(":")
    if mode not in REFINE_MODES:
        raise InputError(f"refine {spec!r}: expected one of {list(REFINE_MODES)}[:categories]")
    if not sep:
        return mode, None
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    if mode == "none" or not wanted:
        raise InputError(f"refine {spec!r}: give 'icp:cat1,cat2' (a mode and categories)")
    if categories is None:
        return mode, None
    unknown = [n for n in wanted if n not in categories]
    if unknown:
        raise InputError(
            f"refine {spec!r}: unknown category {unknown[0]!r}; the model's are "
            f"{', '.join(categories)}"
        )
    return mode, frozenset(by_name(n).id for n in wanted)


def auto_refine(categories: Sequence[str]) -> str:
    """What ``refine="auto"`` means for a model of ``categories``: ICP on laptops
    (``"icp:laptop"``, with the hinge lock) when it has them, else ``"none"``. Laptops are
    the one class where ICP helped on val, for the bundled model and the ones before it;
    on test it also helped the ``cpu_dense`` recipe's model (README)."""
    return "icp:laptop" if "laptop" in categories else "none"


@dataclass(frozen=True)
class Pipeline:
    """The steps after the network; the defaults are the validated pipeline.

    Attributes:
        refine: ``"auto"`` (:func:`auto_refine`, ``Estimator.auto_refine``), ``"none"``,
            ``"icp"`` or ``"icp-scale"``, optionally for some categories only:
            ``"icp:laptop,bottle"`` (:func:`parse_refine`; the categories are checked
            against a model by ``Estimator.resolve``).
        score: ``"joint"``: the detection score times the pose head's confidence;
            ``"detection"``: the detection score alone (:data:`SCORE_HELP`).
        table: ``"snap"``, ``"level"`` or ``"none"`` (:data:`TABLE_HELP`).
        box: ``"grow"`` or ``"recon"`` (:data:`BOX_HELP`).

    Raises:
        InputError: on a mode that does not exist, naming the option.
    """

    refine: str = "auto"
    score: str = "joint"
    table: str = "snap"
    box: str = "grow"

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("score", self.score, SCORE_MODES),
            ("table", self.table, TABLE_MODES),
            ("box", self.box, BOX_MODES),
        ):
            if value not in allowed:
                raise InputError(f"{name}={value!r}: expected one of {list(allowed)}")
        if self.refine != "auto":
            parse_refine(self.refine)  # the categories are checked against a model later

    @classmethod
    def paper(cls) -> Pipeline:
        """The network as the CASS paper scores it: ranked by the detection score, no
        refinement, no table step and the reconstruction's own box."""
        return cls(refine="none", score="detection", table="none", box="recon")

    @classmethod
    def network(cls) -> Pipeline:
        """The network alone, ranked by its pose confidence (the joint score)."""
        return cls(refine="none", table="none", box="recon")

    @classmethod
    def from_args(cls, args) -> Pipeline:
        """From the ``--refine``, ``--score``, ``--table`` and ``--box`` of a command."""
        return cls(refine=args.refine, score=args.score, table=args.table, box=args.box)

    def replace(self, **changes: str) -> Pipeline:
        """A copy with some options changed, e.g. ``Pipeline().replace(table="level")``."""
        return dataclasses.replace(self, **changes)

    def settings(self) -> dict[str, str]:
        """``{"refine": ..., "score": ..., "table": ..., "box": ...}`` (JSON-ready)."""
        return dataclasses.asdict(self)
