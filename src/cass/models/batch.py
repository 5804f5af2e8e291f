"""The batch contract between the data pipeline and :class:`cass.models.CassNet`.

A batch is a ``dict`` of tensors on one device; ``B`` instances (RGB-D observations),
``B3`` extra canonical shapes (the 3D part of a mixed batch), crops of ``H x W`` pixels
(the pipeline's ``S x S``), ``P`` observed points and ``M`` canonical points:

========================  ==============  =====================================================
key                       shape, dtype    meaning
========================  ==============  =====================================================
``rgb``                   (B, 3, H, W) f  colour crop, normalised (mean/std)
``choose``                (B, P) long     flat pixel index ``row * W + col`` of each point
``points``                (B, P, 3) f     observed points, camera frame, metres, not centred
``border``                (B, P, 4) f     each point's nearness to the 4 image edges (only
                                          ``model.border_inputs``; ``datasets.crops``)
``class_id``              (B,) long       NOCS class id 1..6 (``cass.categories``)
``model_points``          (B, M, 3) f     the instance's canonical metric cloud X*_3D
``R``                     (B, 3, 3) f     ground-truth rotation, object to camera
``t``                     (B, 3) f        ground-truth translation, metres
``size``                  (B, 3) f        ground-truth box extent, metres (not used by losses)
``symmetric``             (B,) bool       compare poses up to a turn about y
``shapes``                (B3, M, 3) f    canonical clouds of the mixed batch's 3D part
``shape_class_id``        (B3,) long      their class ids (not used by losses)
========================  ==============  =====================================================

A batch has two halves. The RGB-D half (``rgb`` ... ``symmetric``, ``B >= 1`` rows) and
the shape half (``shapes``, ``shape_class_id``). Either half may be absent, as
``cass.datasets.mixing.collate_mixed`` leaves out a half with no items (and ``shapes``
may have ``B3 = 0`` rows): stage 1 needs at least one half, stages 2 and 3 the RGB-D half;
without shapes the 3D part of L_CASS is skipped. :data:`KEYS_STAGE` lists the RGB-D keys
each stage needs. :func:`check_batch` validates a batch at the model's boundary;
:func:`example_batch` builds a random, geometrically consistent one for tests and
benchmarks.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cass.categories import is_symmetric
from cass.errors import InputError
from cass.losses import quaternion_to_matrix

__all__ = [
    "KEYS_PREDICT",
    "KEYS_SHAPES",
    "KEYS_STAGE",
    "STAGES",
    "check_batch",
    "check_class_id",
    "check_stage",
    "example_batch",
]

STAGES = (1, 2, 3)


def check_stage(stage: int) -> None:
    """Refuse a training stage other than 1, 2 or 3 (one line)."""
    if stage not in STAGES or isinstance(stage, bool):
        raise InputError(f"stage: expected 1, 2 or 3, got {stage!r}")


def check_class_id(class_id: Tensor, B: int, num_classes: int) -> None:
    """Refuse ``class_id`` unless it is a ``(B,)`` long tensor of ids in ``1..num_classes``."""
    if tuple(class_id.shape) != (B,) or class_id.dtype != torch.long:
        raise InputError(
            f"class_id: expected a long tensor of shape ({B},), got {class_id.dtype} "
            f"{tuple(class_id.shape)}"
        )
    if B and (int(class_id.min()) < 1 or int(class_id.max()) > num_classes):
        raise InputError(
            f"class_id: expected ids in 1..{num_classes}, got {sorted(set(class_id.tolist()))}"
        )


#: keys :meth:`cass.models.CassNet.predict` needs
KEYS_PREDICT = ("rgb", "choose", "points", "class_id")
#: the RGB-D half's keys each training stage needs
KEYS_STAGE = {
    1: ("rgb", "choose", "points", "model_points"),
    2: ("rgb", "choose", "points", "class_id", "model_points", "R", "t", "symmetric"),
    3: ("rgb", "choose", "points", "class_id", "model_points", "R", "t", "symmetric"),
}
#: the shape half's keys the losses use
KEYS_SHAPES = ("shapes",)

_FLOAT, _LONG, _BOOL = "float", "long", "bool"
_SPEC: dict[str, tuple[tuple[str, ...], str]] = {
    "rgb": (("B", "3", "H", "W"), _FLOAT),
    "choose": (("B", "P"), _LONG),
    "points": (("B", "P", "3"), _FLOAT),
    "border": (("B", "P", "4"), _FLOAT),
    "class_id": (("B",), _LONG),
    "model_points": (("B", "M", "3"), _FLOAT),
    "R": (("B", "3", "3"), _FLOAT),
    "t": (("B", "3"), _FLOAT),
    "size": (("B", "3"), _FLOAT),
    "symmetric": (("B",), _BOOL),
    "shapes": (("B3", "M3", "3"), _FLOAT),
    "shape_class_id": (("B3",), _LONG),
}


def check_batch(batch: dict, keys: tuple[str, ...]) -> dict[str, int]:
    """Check that ``batch`` has ``keys`` with consistent shapes and dtypes.

    Args:
        batch: the batch dict (see the module docstring).
        keys: the keys needed (e.g. ``KEYS_STAGE[2]``).

    Returns:
        The sizes found: ``{"B": ..., "P": ..., "H": ..., ...}``.

    Raises:
        InputError: naming the missing or malformed key, with expected and actual shape.
    """
    if not isinstance(batch, dict):
        raise InputError(f"batch: expected a dict of tensors, got {type(batch).__name__}")
    sizes: dict[str, int] = {}
    for key in keys:
        if key not in batch:
            raise InputError(f"batch is missing key {key!r}; it has {sorted(batch)}")
        value = batch[key]
        dims, kind = _SPEC[key]
        want = "(" + ", ".join(dims) + ")"
        if not isinstance(value, Tensor):
            raise InputError(
                f"batch[{key!r}]: expected a tensor {want}, got {type(value).__name__}"
            )
        ok_kind = (
            value.is_floating_point()
            if kind == _FLOAT
            else value.dtype == (torch.long if kind == _LONG else torch.bool)
        )
        if not ok_kind:
            raise InputError(f"batch[{key!r}]: expected a {kind} tensor, got {value.dtype}")
        if value.ndim != len(dims):
            raise InputError(f"batch[{key!r}]: expected shape {want}, got {tuple(value.shape)}")
        for name, n in zip(dims, value.shape, strict=True):
            if name.isdigit():
                ok = n == int(name)
            else:
                ok = sizes.setdefault(name, n) == n
            if not ok:
                got = ", ".join(f"{d}={sizes[d]}" for d in dims if d in sizes)
                raise InputError(
                    f"batch[{key!r}]: expected shape {want} ({got}), got {tuple(value.shape)}"
                )
    if sizes.get("B", 1) < 1:
        raise InputError("batch: expected at least one RGB-D instance (B >= 1), got B = 0")
    if "P" in sizes and sizes["P"] < 1:
        raise InputError("batch['points']: expected at least one observed point, got P = 0")
    return sizes


def _random_rotations(n: int, generator: torch.Generator) -> Tensor:
    q = torch.randn(n, 4, generator=generator, dtype=torch.float64)
    return quaternion_to_matrix(q)


def _random_shapes(n: int, m: int, generator: torch.Generator) -> Tensor:
    """Random canonical clouds: points on boxes-with-rounded-corners of random metric size."""
    d = torch.randn(n, m, 3, generator=generator, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    d = d.sign() * d.abs().pow(0.5)  # squarish superellipsoid
    half = 0.03 + 0.1 * torch.rand(n, 1, 3, generator=generator, dtype=torch.float64)
    return d * half


def example_batch(
    cfg,
    batch_size: int = 2,
    n_shapes: int = 2,
    crop_size: int = 32,
    *,
    seed: int = 0,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> dict[str, Tensor]:
    """A random but geometrically consistent batch (for tests, benchmarks and smoke runs).

    Instances are random superellipsoid clouds of metric size, posed by random rotations
    about half a metre in front of the camera; ``points`` are the camera-facing half of the
    posed cloud with millimetre noise, ``choose`` random pixels of the crop.

    Args:
        cfg: a :class:`cass.models.ModelConfig` (``n_points``, ``n_obs_points``,
            ``num_classes`` are used).
        batch_size: B.
        n_shapes: B3.
        crop_size: S (crops are ``S x S``).
        seed: seed of a private generator (the global RNG is untouched).
        device: where to put the tensors.
        dtype: float dtype.

    Returns:
        The batch dict with every key of the module docstring.
    """
    g = torch.Generator().manual_seed(seed)
    B, B3, M, P = batch_size, n_shapes, cfg.n_points, cfg.n_obs_points
    model_points = _random_shapes(B, M, g)
    R = _random_rotations(B, g)
    t = torch.stack(
        [
            0.2 * torch.rand(B, generator=g, dtype=torch.float64) - 0.1,
            0.2 * torch.rand(B, generator=g, dtype=torch.float64) - 0.1,
            0.5 + 0.3 * torch.rand(B, generator=g, dtype=torch.float64),
        ],
        dim=1,
    )
    posed = model_points @ R.transpose(1, 2) + t[:, None]
    # the half of each cloud nearer to the camera, resampled to P points
    view = (t / t.norm(dim=1, keepdim=True))[:, None]
    depth_order = ((posed - t[:, None]) * view).sum(-1)
    visible = depth_order.argsort(dim=1)[:, : max(1, M // 2)]
    pick = torch.randint(0, visible.shape[1], (B, P), generator=g)
    idx = torch.gather(visible, 1, pick)
    points = torch.gather(posed, 1, idx[..., None].expand(B, P, 3))
    points = points + 0.001 * torch.randn(B, P, 3, generator=g, dtype=torch.float64)
    class_id = torch.randint(1, cfg.num_classes + 1, (B,), generator=g)
    symmetric = torch.tensor(
        [c <= 6 and is_symmetric(c, handle_visible=False) for c in class_id.tolist()],
        dtype=torch.bool,
    )
    size = model_points.amax(1) - model_points.amin(1)
    batch = {
        "rgb": torch.randn(B, 3, crop_size, crop_size, generator=g, dtype=torch.float64),
        "choose": torch.randint(0, crop_size * crop_size, (B, P), generator=g),
        "points": points,
        "class_id": class_id,
        "model_points": model_points,
        "R": R,
        "t": t,
        "size": size,
        "symmetric": symmetric,
        "shapes": _random_shapes(B3, M, g),
        "shape_class_id": torch.randint(1, cfg.num_classes + 1, (B3,), generator=g),
        # drawn last so that the other keys stay as they were before it existed; about
        # a fifth of the entries near an edge (> 0), the rest 0
        "border": (5 * torch.rand(B, P, 4, generator=g, dtype=torch.float64) - 4).clamp(0, 1),
    }
    out = {}
    for k, v in batch.items():
        v = v.to(dtype) if v.is_floating_point() else v
        out[k] = v.to(device) if device is not None else v
    return out
