"""The NOCS categories: ids, names, ShapeNet synsets, symmetry rules and canonical frames.

This module is the single place where the class list lives; every other module (data
engine, losses, evaluator) asks it rather than hard-coding ids.

Canonical object frame (shared by all categories, as in NOCS): right-handed, **y up**, the
origin at the centre of the object's tight axis-aligned bounding box, metric units (metres).
A shape's size is the extent of that box, ``(sx, sy, sz)``. Per category:

- ``bottle``: axis of revolution along +y, cap at +y.
- ``bowl``: axis of revolution along +y, opening at +y.
- ``camera``: bottom of the body on -y, lens barrel pointing along +z.
- ``can``: axis along +y.
- ``laptop``: the hinge line along x; the closed-lid direction is +y; the base lies in the
  x-z plane at the bottom of the box with its front edge towards +z; the lid rises from the
  hinge at the back (-z) and leans back by its opening angle.
- ``mug``: axis of the body along +y, open top at +y, the handle on **+x**.

Symmetry (used identically by losses and metrics): bottle, bowl and can are treated as
rotationally symmetric about y; a mug only when its handle is not visible in the image.

End-over-end look-alikes (used only by a training loss, never by the metrics): a bottle,
a can or a mug lying on its side looks nearly the same turned end over end (a half-turn
about x), so a partial view may not tell the two poses apart.
"""

from __future__ import annotations

from dataclasses import dataclass

from cass.errors import InputError

__all__ = [
    "Category",
    "CATEGORIES",
    "NAMES",
    "BG_ID",
    "IDS",
    "by_id",
    "by_name",
    "has_handle",
    "is_symmetric",
    "resolve",
]

BG_ID = 0


@dataclass(frozen=True)
class Category:
    """One object category.

    Attributes:
        id: NOCS class id (1..6 for the NOCS categories; 0 is background).
        name: lower-case name used on the command line and in reports.
        synset: ShapeNetCore synset id (folder name) of the category.
        symmetry: ``"y"`` if rotationally symmetric about the canonical y axis,
            ``"y_if_handle_hidden"`` for mugs, ``None`` otherwise.
        flips: whether the shape looks nearly alike after a half-turn about the canonical
            x axis (end over end), which ``model.flip_canonical`` takes into account.
        lies: whether an instance may rest on its side (the data engine lays some down);
            the others always stand, so their ``y`` axis is the table normal.
    """

    id: int
    name: str
    synset: str
    symmetry: str | None
    flips: bool = False
    lies: bool = False


CATEGORIES: tuple[Category, ...] = (
    Category(1, "bottle", "02876657", "y", flips=True, lies=True),
    Category(2, "bowl", "02880940", "y"),
    Category(3, "camera", "02942699", None),
    Category(4, "can", "02946921", "y", flips=True, lies=True),
    Category(5, "laptop", "03642806", None),
    Category(6, "mug", "03797390", "y_if_handle_hidden", flips=True, lies=True),
)

NAMES: tuple[str, ...] = tuple(c.name for c in CATEGORIES)
IDS: frozenset[int] = frozenset(c.id for c in CATEGORIES)
_BY_ID = {c.id: c for c in CATEGORIES}
_BY_NAME = {c.name: c for c in CATEGORIES}


def by_id(class_id: int) -> Category:
    """Return the category with NOCS class id ``class_id`` (1..6)."""
    try:
        return _BY_ID[int(class_id)]
    except KeyError:
        raise InputError(
            f"unknown class id {class_id!r}; expected one of {sorted(_BY_ID)}"
        ) from None


def by_name(name: str) -> Category:
    """Return the category called ``name`` (case-insensitive)."""
    try:
        return _BY_NAME[name.strip().lower()]
    except KeyError:
        raise InputError(f"unknown category {name!r}; expected one of {list(NAMES)}") from None


def resolve(names: str | list[str] | tuple[str, ...] | None) -> tuple[Category, ...]:
    """Parse a category selection: ``None``/``"all"`` -> all, a comma list, or a list of names."""
    if names is None or names == "all":
        return CATEGORIES
    if isinstance(names, str):
        names = [n for n in names.split(",") if n.strip()]
    if not names:
        raise InputError("empty category list; expected names from " + ", ".join(NAMES))
    return tuple(by_name(n) for n in names)


def has_handle(class_id: int) -> bool:
    """Whether the class has a handle on its +x side that breaks its symmetry (mugs)."""
    return by_id(class_id).symmetry == "y_if_handle_hidden"


def is_symmetric(class_id: int, handle_visible: bool = True) -> bool:
    """Whether poses of this class are compared up to a rotation about y.

    Args:
        class_id: NOCS class id.
        handle_visible: for mugs, whether the handle can be seen in the image.
    """
    sym = by_id(class_id).symmetry
    if sym == "y":
        return True
    if sym == "y_if_handle_hidden":
        return not handle_visible
    return False
