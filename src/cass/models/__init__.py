"""The learnable CASS system: encoders, the folding decoder, the pose head, the network.

Public API::

    ModelConfig, PRESETS                      configuration and presets (tiny, cpu, paper)
    CassNet, count_parameters                 the assembled network
    NocsNet, build_net                        the NOCS-map baseline; a config's network
    PointNetEncoder, FoldingDecoder, PhotometricCNN, PhotometricFeature,
    RGBDEncoder, ShapeVAE, LatentHead, Latent, PoseHead, PoseOutput,
    DensePoseHead, DenseOutput, pool_votes      (one pose from the dense head's votes)
    check_batch, example_batch, KEYS_STAGE, KEYS_SHAPES, KEYS_PREDICT   the batch contract

Losses are in :mod:`cass.losses`.
"""

from cass.models.batch import KEYS_PREDICT, KEYS_SHAPES, KEYS_STAGE, check_batch, example_batch
from cass.models.cass_net import CassNet, count_parameters
from cass.models.config import PRESETS, ModelConfig
from cass.models.factory import build_net
from cass.models.folding import FoldingDecoder, template_points
from cass.models.nocs_net import NocsNet
from cass.models.photometric import PhotometricCNN, PhotometricFeature, gather_pixels
from cass.models.pointnet import PointNetEncoder
from cass.models.pose_head import DenseOutput, DensePoseHead, PoseHead, PoseOutput
from cass.models.rgbd_encoder import RGBDEncoder
from cass.models.vae import Latent, LatentHead, ShapeVAE
from cass.models.votes import pool_votes

__all__ = [
    "KEYS_PREDICT",
    "KEYS_SHAPES",
    "KEYS_STAGE",
    "PRESETS",
    "CassNet",
    "DenseOutput",
    "DensePoseHead",
    "FoldingDecoder",
    "Latent",
    "LatentHead",
    "ModelConfig",
    "NocsNet",
    "PhotometricCNN",
    "PhotometricFeature",
    "PointNetEncoder",
    "PoseHead",
    "PoseOutput",
    "RGBDEncoder",
    "ShapeVAE",
    "build_net",
    "check_batch",
    "count_parameters",
    "example_batch",
    "gather_pixels",
    "pool_votes",
    "template_points",
]
