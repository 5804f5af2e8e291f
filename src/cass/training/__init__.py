"""Three-stage CASS training: configs, the loop, checkpoints, distributed, validation."""

from cass.training.config import TrainConfig, apply_overrides, load_config
from cass.training.trainer import TrainingError, build_model, train

__all__ = ["TrainConfig", "TrainingError", "apply_overrides", "build_model", "load_config", "train"]
