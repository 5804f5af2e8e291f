"""The batches each training stage is served: mixed views and shapes, or pose instances.

Stage 1 trains L_CASS on mixed batches of RGB-D instances and canonical shapes
(``data.rgbd_per_batch``, ``data.mixing``). Stages 2 and 3 train the pose, which only
instances inform: with ``data.pose_batch = K > 0`` they get their own loader of ``K``
instances per step (the paper's 8), stage 2 without shapes and stage 3 with
``batch_size - rgbd_per_batch`` shapes beside them for L_CASS's 3D term. With
``data.pose_batch = 0`` one mixed loader serves every stage (the behaviour of the presets
that predate it). The NOCS baseline (``model.method: nocs``) learns from instances alone:
one instance loader of ``pose_batch`` (or ``batch_size``) serves all its stages.

Each stage's loader has its own seed (``seed + 1000 * (stage - 1)`` when the stages do not
share one), so its sequence is a pure function of the config and resumes exactly
(:class:`~cass.datasets.mixing.MixedBatchLoader`).
"""

from __future__ import annotations

from cass.categories import resolve
from cass.training import distributed
from cass.training.config import TrainConfig

__all__ = ["StageLoaders"]


class StageLoaders:
    """Builds (once, when first asked) and hands out each stage's loader.

    Args:
        cfg: the training config.
        model_config: the model config dict (point counts, ``method``).
        instances: the training instance dataset (oversampled as configured).
        info: the process's distributed info.
    """

    def __init__(self, cfg: TrainConfig, model_config: dict, instances, info: distributed.DistInfo):
        self.cfg, self.model_config, self.instances, self.info = cfg, model_config, instances, info
        self._shapes = None
        self._loaders: dict[str, object] = {}

    def plan(self, stage: int) -> tuple[str, int, int, str]:
        """``(key, instances per batch, shapes per batch, mixing)`` of ``stage``'s loader;
        stages with the same key share one loader."""
        d, b = self.cfg.data, self.cfg.schedule.batch_size
        if self.model_config.get("method", "cass") == "nocs":
            return "instances", d.pose_batch or b, 0, "fixed"
        if d.pose_batch == 0 or stage == 1:
            return "mixed", d.rgbd_per_batch, b - d.rgbd_per_batch, d.mixing
        shapes = 0 if stage == 2 else b - d.rgbd_per_batch
        return f"pose{stage}", d.pose_batch, shapes, "fixed"

    def for_stage(self, stage: int):
        """The :class:`~cass.datasets.mixing.MixedBatchLoader` of ``stage`` (1, 2 or 3)."""
        from cass.datasets.mixing import MixedBatchLoader

        key, n_rgbd, n_shapes, mixing = self.plan(stage)
        if key not in self._loaders:
            offset = 1000 * (stage - 1) if key == f"pose{stage}" else 0  # shared: stage 1's
            self._loaders[key] = MixedBatchLoader(
                self.instances,
                self.shapes() if n_shapes else None,
                batch_size=n_rgbd + n_shapes,
                rgbd_per_batch=n_rgbd,
                seed=self.cfg.seed + offset,
                rank=self.info.rank,
                world_size=self.info.world_size,
                num_workers=self.cfg.data.num_workers,
                mixing=mixing,
            )
        return self._loaders[key]

    def shapes(self):
        """The canonical training shapes (built once)."""
        if self._shapes is None:
            from cass.datasets.shape_set import ShapeCloudDataset

            d = self.cfg.data
            self._shapes = ShapeCloudDataset(
                [c.name for c in resolve(d.categories)],
                split="train",
                n_per_category=d.shapes_per_category,
                m=self.model_config["n_points"],
            )
        return self._shapes

    def close(self) -> None:
        """Stop every loader's workers."""
        for loader in self._loaders.values():
            loader.close()
