"""One place that turns a :class:`ModelConfig` into its network (``model.method``)."""

from __future__ import annotations

from torch import nn

from cass.errors import InputError
from cass.models.config import ModelConfig

__all__ = ["build_net"]


def build_net(cfg: ModelConfig) -> nn.Module:
    """:class:`~cass.models.CassNet` for ``method: cass``, :class:`~cass.models.NocsNet`
    for ``method: nocs``."""
    if not isinstance(cfg, ModelConfig):
        raise InputError(f"build_net: expected a ModelConfig, got {type(cfg).__name__}")
    if cfg.method == "nocs":
        from cass.models.nocs_net import NocsNet

        return NocsNet(cfg)
    from cass.models.cass_net import CassNet

    return CassNet(cfg)
