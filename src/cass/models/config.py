"""The CASS network's configuration: one typed dataclass, three presets, plain-dict round trip.

Every size of every module lives here, so a YAML file, a command-line override or a
checkpoint fully describes the network. Presets:

- ``tiny``: a few thousand parameters, a step in milliseconds; for tests.
- ``cpu``: a model worth training for about two hours on a 2-core CPU at batch 8
  (latent 256, the release's widths halved).
- ``paper``: the paper's and release's settings (latent N = 1024, M = P = 500 points).

Example:
    >>> cfg = ModelConfig.preset("cpu", no_vae=True)
    >>> ModelConfig.from_dict(cfg.to_dict()) == cfg
    True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from cass.categories import CATEGORIES
from cass.errors import InputError

__all__ = [
    "ModelConfig",
    "PRESETS",
    "TEMPLATES",
    "POOLS",
    "GEO_POOLS",
    "RGBD_POOLS",
    "ROTATIONS",
    "POSE_HEADS",
    "METHODS",
]

TEMPLATES = ("ellipsoid", "sphere")
POOLS = ("mean", "max")
GEO_POOLS = (*POOLS, "mean+max")
RGBD_POOLS = ("pool", *GEO_POOLS)
ROTATIONS = ("quaternion", "6d")
POSE_HEADS = ("global", "dense")
METHODS = ("cass", "nocs")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes, loss weights and ablation switches of :class:`cass.models.CassNet`.

    Attributes:
        method: ``"cass"`` (the default: :class:`cass.models.CassNet`) or ``"nocs"``, the
            NOCS-map baseline of Wang et al. 2019 (:class:`cass.models.NocsNet`: each
            observed pixel's NOCS coordinates regressed from the colour crop, the pose and
            size from a RANSAC Umeyama fit of them to the depth points). The baseline uses
            ``pose_pho_channels``, ``cnn_dims``, ``pose_hidden``, ``num_classes``,
            ``n_obs_points`` and the ``nocs_*`` keys; the CASS-only keys are ignored.
        nocs_symmetry_steps: with ``method: nocs``, the turns about y over which a
            symmetric row's loss takes its minimum (NOCS uses 6).
        nocs_ransac_iterations: RANSAC hypotheses of the baseline's Umeyama fit (NOCS 128,
            :func:`cass.geometry.alignment.ransac_umeyama`).
        latent_dim: N, the CASS code length and the width of F_vf, F_pho and F_geo
            (paper 1024).
        n_points: M, points of a canonical cloud: the decoder's output and the expected
            size of ``shapes`` / ``model_points`` (paper 500).
        n_obs_points: P, observed points sampled from the object's mask (paper 500).
        pho_channels: per-pixel colour feature channels of the RGB-D encoder's CNN
            (release 32).
        pose_pho_channels: per-pixel channels of the pose branch's separate CNN before it
            is averaged over the object's pixels and projected to N (the paper: N per
            pixel, averaged, no projection; see ``pho_project``).
        pho_project: project the averaged per-pixel colour feature to N with a linear layer
            (true, every preset before the paper's); false gives the paper's F_pho, the
            plain average of N-channel pixels, and needs ``pose_pho_channels ==
            latent_dim``.
        cnn_dims: widths of the photometric encoder-decoder at full resolution, 1/2, 1/4,
            ... ; ``len(cnn_dims) - 1`` stride-2 stages, so crops are padded to a multiple
            of ``2 ** (len(cnn_dims) - 1)``.
        pointnet_dims: per-point widths ``(l1, l2, f1, f2, ...)``. The 3D PointNet runs
            ``3 -> l1 -> l2 -> f1 -> f2 -> ... -> latent_dim``; the RGB-D encoder runs
            geometry ``3 -> l1 -> l2`` and colour ``pho_channels -> l1 -> l2`` per point,
            concatenates them (``2 * l2`` channels in the ``f1`` slot, DenseFusion's
            256 = 2 * 128) and runs ``2 * l2 -> f2 -> ... -> latent_dim``. At least three.
        pool: how per-point features become a global one, ``"mean"`` (DenseFusion and the
            CASS release average-pool) or ``"max"`` (PointNet).
        rgbd_pool: the RGB-D encoder's own pooling: ``"pool"`` (the default: the value of
            ``pool``, so a checkpoint saved without this key keeps its pooling), ``"mean"``,
            ``"max"`` or ``"mean+max"`` (both concatenated, so its latent heads see 2N
            features; our addition). The size is the box of the RGB-D code's
            reconstruction, and a mean of per-point features says little about how far the
            observed points reach; ``mean+max`` lowers the RGB-D size error (measured:
            docs/results.md, Design choices). A mean-pooled checkpoint warm-starts a
            ``mean+max`` one exactly (the max's weights start at zero;
            :meth:`CassNet.appended_inputs`).
        geo_pool: how F_geo pools its PointNet's per-point features, ``"mean"`` (the
            release; every preset), ``"max"`` or ``"mean+max"`` (both concatenated, so
            F_geo is 2N wide). The weights stay shared with the VAE
            encoder (unless ``no_dm``); only the pooling differs. A mug's handle is 1-3%
            of its observed points, which a mean hardly sees; a max sees it, but also every
            stray background point of an imperfect mask (measured: docs/results.md, Design
            choices).
        decoder_hidden: hidden width of each FoldingNet fold (paper 512).
        template: the decoder's fixed point set, ``"ellipsoid"`` (the paper) or ``"sphere"``.
        template_axes: the ellipsoid's semi-axes (x, y, z); a unit-scale input, not metres.
        pose_hidden: hidden widths of the rotation and of the translation branch of the
            pose head (release 640, 256, 128).
        rotation: the pose head's rotation output, ``"quaternion"`` (the paper) or ``"6d"``
            (Zhou et al.'s continuous representation, our choice for ``cpu``, as it gives
            the lower rotation error; measured: docs/results.md, Design choices).
        pose_head: ``"global"`` (the paper: one pose per instance from the pooled features)
            or ``"dense"`` (our addition, DenseFusion's per-point voting): every observed
            point's F_geo feature, concatenated with the global [F_vf, F_pho, F_geo], gives
            a rotation, a translation offset from that point and a confidence; training
            weighs each vote's L_pose by its confidence, minus ``confidence_weight * log
            c``, and inference pools the votes (``vote_radius``). A pooled feature averages
            away small asymmetric parts (a mug's handle, a camera's lens); per-point votes
            near them still see them (measured: docs/results.md, Design choices).
        dense_pixels: with ``pose_head: dense``, each point's vote also sees the pose
            CNN's per-pixel colour feature at that point's pixel (``pose_pho_channels``
            wide; DenseFusion's pixel-wise fusion; our addition, false by default). The
            averaged F_pho tells a vote nothing about the colour at its own point; the
            pixel under the point does (measured: docs/results.md, Design choices). A
            checkpoint without it warm-starts one with it unchanged
            (:func:`cass.training.checkpoint.init_from_checkpoint` starts the new input
            columns at zero).
        border_inputs: with ``pose_head: dense``, each vote also sees how near its pixel
            is to each image edge and how near the object comes to each
            (``batch["border"]``, :func:`cass.datasets.crops.border_proximity`, and its
            maximum over the observed points, which have depth; 8 inputs, our addition,
            false by default). The crop is moved inside the image, so without them an
            object cut by the border looks like a smaller whole one. A checkpoint without
            them warm-starts one with them unchanged (their weights start at zero, and the
            inputs are 0 for an object away from every edge); turning ``dense_pixels`` on
            later restarts the head's first layers, as the pixel inputs go before these.
        dense_points: votes trained per instance (a random subset of the observed points,
            to bound the cost); inference uses every observed point.
        confidence_weight: ``w`` of the dense head's ``- w * log c`` term (DenseFusion
            0.015).
        vote_radius: how the dense head's votes give one pose (metres; our addition,
            :func:`cass.models.votes.pool_votes`): the confidence-weighted mean of the
            votes within this distance of their per-axis median translation (the most
            confident vote when none is), or, with 0, DenseFusion's most confident vote.
            The pooled votes are less noisy than the most confident one (measured:
            docs/results.md, Design choices). It changes no weights, so it applies to any
            dense checkpoint; for DenseFusion's rule, build the net from
            ``config.replace(vote_radius=0.0)``.
        num_classes: number of object classes; class ids are ``1..num_classes``.
        kl_weight: beta, the weight of the KL term in L_CASS. Chamfer is in square metres
            and the KL in nats summed over channels, so beta is small (a larger one costs
            Chamfer distance; measured: docs/results.md, Design choices).
        logvar_init: initial bias of the log-variance heads: -4 (sigma ~0.14) rather than
            0, whose unit-variance samples drown the code early on (measured:
            docs/results.md, Design choices).
        box_weight: weight of :func:`cass.losses.box_extent_loss` in L_CASS (our addition;
            0 gives the paper's loss). The size is the box of the reconstruction, and
            Chamfer alone leaves a few points of each pole of the template outside the
            shape, so the boxes come out too large (measured: docs/results.md, Design
            choices).
        pose_weight: weight of L_pose in the stage-3 sum L_CASS + pose_weight * L_pose.
        rot_weight: weight of a direct rotation term added to L_pose (our addition; 0 gives
            the paper's loss): squared Frobenius distance of the rotation matrices, or of
            the y axes for symmetric rows (:func:`cass.losses.rotation_loss`). ADD alone
            has local minima at flipped poses (measured: docs/results.md, Design choices).
        flip_canonical: train the ``flip_categories`` on the end-over-end turn of their
            pose whose y axis faces the camera (:func:`cass.losses.view_canonical_flip`;
            our addition; false gives the paper's loss). Upright objects seen from above
            keep their pose. Without it, a lying can whose two ends the view cannot tell
            apart gets opposite targets whose mean is no pose at all, and lying bottles,
            cans and mugs come out upright. With it (and the lying instances drawn more
            often, ``data.lying_repeat``) most of their errors are the wrong end (measured:
            docs/results.md, Design choices).
        flip_categories: the categories ``flip_canonical`` turns, a comma list of names
            (default: those with ``flips``, bottle, can and mug).
        code_weight: weight of the L2 code loss that ``no_bm`` adds to L_CASS.
        no_cass: Table 3 "w/o CASS": the pose head sees [F_pho, F_geo] only (2N).
        no_dm: "w/o DM": F_geo from a separate PointNet, not the VAE's shared encoder. A
            separate PointNet has no loss but the pose loss, so it is trained with the
            other pose-dependent feature extractors (stage 2: F_pho's CNN, the pose head
            and it; stage 3: everything), where the shared one is trained by the VAE in
            stage 1, frozen in stage 2 and fine-tuned in stage 3. Everything else is the
            full model's: the stage lengths, learning rates, data, seed, which other modules
            each stage freezes, the losses. What the ablation removes is therefore the
            weight sharing and everything it brings: F_geo drawn from the VAE's
            distribution, and F_geo's weights learnt from canonical shapes before any pose.
        no_vae: "w/o VAE": plain auto-encoders, no sampling, no KL.
        no_bm: "w/o BM": no batch mixing; the two halves of a stage-1 batch are decoded
            apart (shapes by the VAE, views by the RGB-D encoder), and the RGB-D encoder's
            code is pulled to the 3D encoder's code of the same instance's ``model_points``
            (computed without gradient in eval mode) by an L2 loss added to L_CASS, beside
            its own reconstruction loss, as the paper adds it.
    """

    method: str = "cass"
    nocs_symmetry_steps: int = 6
    nocs_ransac_iterations: int = 128
    latent_dim: int = 1024
    n_points: int = 500
    n_obs_points: int = 500
    pho_channels: int = 32
    pose_pho_channels: int = 128
    pho_project: bool = True
    cnn_dims: tuple[int, ...] = (32, 64, 128, 256)
    pointnet_dims: tuple[int, ...] = (64, 128, 256, 512)
    pool: str = "mean"
    rgbd_pool: str = "pool"
    geo_pool: str = "mean"
    decoder_hidden: int = 512
    template: str = "ellipsoid"
    template_axes: tuple[float, float, float] = (1.0, 0.75, 0.5)
    pose_hidden: tuple[int, ...] = (640, 256, 128)
    rotation: str = "quaternion"
    pose_head: str = "global"
    dense_pixels: bool = False
    border_inputs: bool = False
    dense_points: int = 64
    confidence_weight: float = 0.015
    vote_radius: float = 0.03
    num_classes: int = 6
    kl_weight: float = 1e-6
    logvar_init: float = -4.0
    box_weight: float = 0.0
    pose_weight: float = 1.0
    rot_weight: float = 0.05
    flip_canonical: bool = False
    flip_categories: str = ",".join(c.name for c in CATEGORIES if c.flips)
    code_weight: float = 1.0
    no_cass: bool = False
    no_dm: bool = False
    no_vae: bool = False
    no_bm: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_field(f.name, f.type, getattr(self, f.name))
        if len(self.pointnet_dims) < 3:
            raise InputError(
                f"model config key 'pointnet_dims': expected at least 3 widths "
                f"(l1, l2, f1, ...), got {list(self.pointnet_dims)}"
            )
        if len(self.cnn_dims) < 2:
            raise InputError(
                f"model config key 'cnn_dims': expected at least 2 widths, got "
                f"{list(self.cnn_dims)}"
            )
        if len(self.template_axes) != 3 or min(self.template_axes) <= 0:
            raise InputError(
                f"model config key 'template_axes': expected 3 positive semi-axes, got "
                f"{list(self.template_axes)}"
            )
        if self.template not in TEMPLATES:
            raise InputError(
                f"model config key 'template': expected one of {list(TEMPLATES)}, got "
                f"{self.template!r}"
            )
        if self.rotation not in ROTATIONS:
            raise InputError(
                f"model config key 'rotation': expected one of {list(ROTATIONS)}, got "
                f"{self.rotation!r}"
            )
        names = {c.name for c in CATEGORIES}
        unknown = [n for n in self.flip_category_names if n not in names]
        if unknown:
            raise InputError(
                f"model config key 'flip_categories': unknown categories {unknown}; expected "
                f"names among {sorted(names)}, comma-separated"
            )
        if not self.pho_project and self.pose_pho_channels != self.latent_dim:
            raise InputError(
                "model config key 'pho_project': false averages the pixels' features into "
                f"F_pho as they are, so pose_pho_channels must equal latent_dim "
                f"({self.latent_dim}), got {self.pose_pho_channels}"
            )
        for name, allowed in (
            ("method", METHODS),
            ("pool", POOLS),
            ("rgbd_pool", RGBD_POOLS),
            ("geo_pool", GEO_POOLS),
            ("pose_head", POSE_HEADS),
        ):
            if getattr(self, name) not in allowed:
                raise InputError(
                    f"model config key {name!r}: expected one of {list(allowed)}, got "
                    f"{getattr(self, name)!r}"
                )
        if self.dense_pixels and self.pose_head != "dense":
            raise InputError(
                "model config key 'dense_pixels': per-pixel features feed the dense head's "
                f"votes; it needs pose_head 'dense', got {self.pose_head!r}"
            )
        if self.border_inputs and self.pose_head != "dense":
            raise InputError(
                "model config key 'border_inputs': the image-edge inputs feed the dense "
                f"head's votes; it needs pose_head 'dense', got {self.pose_head!r}"
            )
        for name in (
            "kl_weight",
            "box_weight",
            "pose_weight",
            "rot_weight",
            "code_weight",
            "confidence_weight",
            "vote_radius",
        ):
            if getattr(self, name) < 0:
                raise InputError(f"model config key {name!r}: expected >= 0")

    @property
    def flip_category_names(self) -> list[str]:
        """The names in :attr:`flip_categories`."""
        return [n.strip() for n in self.flip_categories.split(",") if n.strip()]

    @property
    def rgbd_pooling(self) -> str:
        """The RGB-D encoder's pooling: :attr:`rgbd_pool`, or :attr:`pool` for ``"pool"``."""
        return self.pool if self.rgbd_pool == "pool" else self.rgbd_pool

    @property
    def feature_dims(self) -> int:
        """Width of the pose head's input: 3N, or 2N with ``no_cass``; one N more with
        ``geo_pool: mean+max``."""
        parts = (2 if self.no_cass else 3) + (self.geo_pool == "mean+max")
        return parts * self.latent_dim

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (ints, floats, bools, strings, lists), safe for ``yaml.safe_dump``."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Build from a plain dict (a YAML section, a checkpoint); missing keys keep defaults.

        Raises:
            InputError: on an unknown key (named) or a value of the wrong type or range.
        """
        if not isinstance(d, dict):
            raise InputError(f"model config: expected a mapping, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        for k in d:
            if k not in names:
                raise InputError(f"unknown model config key {k!r}; expected one of {sorted(names)}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kwargs)

    def replace(self, **overrides: Any) -> ModelConfig:
        """A copy with some values changed (validated like :meth:`from_dict`)."""
        return ModelConfig.from_dict({**self.to_dict(), **overrides})

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> ModelConfig:
        """One of ``"tiny"``, ``"cpu"``, ``"paper"``, with optional overrides."""
        try:
            base = PRESETS[name]
        except KeyError:
            raise InputError(
                f"unknown model preset {name!r}; expected one of {sorted(PRESETS)}"
            ) from None
        return cls.from_dict({**base, **overrides})

    @classmethod
    def tiny(cls, **overrides: Any) -> ModelConfig:
        """The ``tiny`` preset (tests)."""
        return cls.preset("tiny", **overrides)

    @classmethod
    def cpu(cls, **overrides: Any) -> ModelConfig:
        """The ``cpu`` preset (about two hours of training on a 2-core CPU)."""
        return cls.preset("cpu", **overrides)

    @classmethod
    def paper(cls, **overrides: Any) -> ModelConfig:
        """The ``paper`` preset (N = 1024, release widths; a GPU)."""
        return cls.preset("paper", **overrides)


def _check_field(name: str, annotation: Any, value: Any) -> None:
    ann = str(annotation)
    bad = None
    if ann == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            bad = "a positive integer"
    elif ann == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad = "a number"
    elif ann == "bool":
        if not isinstance(value, bool):
            bad = "true or false"
    elif ann == "str":
        if not isinstance(value, str):
            bad = "a string"
    elif ann.startswith("tuple[int"):
        if (
            not isinstance(value, tuple)
            or not value
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)
        ):
            bad = "a non-empty list of positive integers"
    elif ann.startswith("tuple[float"):
        if not isinstance(value, tuple) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            bad = "a list of numbers"
    if bad is not None:
        raise InputError(f"model config key {name!r}: expected {bad}, got {value!r}")


PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {
        "latent_dim": 32,
        "n_points": 64,
        "n_obs_points": 64,
        "pho_channels": 8,
        "pose_pho_channels": 8,
        "cnn_dims": [4, 8, 8, 16],
        "pointnet_dims": [16, 16, 32, 32],
        "decoder_hidden": 32,
        "pose_hidden": [32, 16],
    },
    "cpu": {
        "latent_dim": 256,
        "n_points": 500,
        "n_obs_points": 500,
        "pho_channels": 32,
        "pose_pho_channels": 64,
        "cnn_dims": [16, 32, 64, 128],
        "pointnet_dims": [32, 64, 128, 256],
        "decoder_hidden": 256,
        "pose_hidden": [320, 128, 64],
        "rotation": "6d",
        "box_weight": 1.0,
    },
    # the paper's losses and sizes (docs/reproduction.md lists what still differs): KL
    # summed with the two Chamfer terms (kl_weight 1), no rotation term, F_pho the average
    # of N-channel pixel features
    "paper": {
        "latent_dim": 1024,
        "n_points": 500,
        "n_obs_points": 500,
        "pho_channels": 32,
        "pose_pho_channels": 1024,
        "pho_project": False,
        "kl_weight": 1.0,
        "rot_weight": 0.0,
        "cnn_dims": [32, 64, 128, 256],
        "pointnet_dims": [64, 128, 256, 512],
        "decoder_hidden": 512,
        "pose_hidden": [640, 256, 128],
    },
}
