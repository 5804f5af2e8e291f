"""ModelConfig: presets, plain-dict / YAML round trip, clear errors for bad keys and values."""

import pytest
import yaml

from cass.errors import InputError
from cass.models import PRESETS, ModelConfig


def test_defaults_are_the_paper_settings():
    cfg = ModelConfig()
    assert cfg.latent_dim == 1024 and cfg.n_points == 500 and cfg.n_obs_points == 500
    assert cfg.pho_channels == 32 and cfg.decoder_hidden == 512 and cfg.template == "ellipsoid"
    assert cfg.pointnet_dims == (64, 128, 256, 512) and cfg.num_classes == 6
    # the paper preset is the defaults' sizes with the paper's losses and F_pho
    paper = ModelConfig.paper()
    assert (
        paper.replace(
            pose_pho_channels=cfg.pose_pho_channels,
            pho_project=True,
            kl_weight=cfg.kl_weight,
            rot_weight=cfg.rot_weight,
        )
        == cfg
    )
    assert paper.kl_weight == 1.0 and paper.rot_weight == 0.0 and not paper.pho_project
    assert paper.pose_pho_channels == paper.latent_dim and paper.method == "cass"
    assert cfg.feature_dims == 3 * 1024
    assert ModelConfig(no_cass=True).feature_dims == 2 * 1024
    assert cfg.pose_head == "global"  # the paper's single pose per instance


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip_through_yaml(name):
    cfg = ModelConfig.preset(name)
    d = cfg.to_dict()
    text = yaml.safe_dump(d)  # plain types only
    assert ModelConfig.from_dict(yaml.safe_load(text)) == cfg
    assert getattr(ModelConfig, name)() == cfg


def test_preset_sizes():
    assert ModelConfig.tiny().latent_dim == 32
    cpu = ModelConfig.cpu()
    assert cpu.latent_dim == 256 and cpu.pho_channels == 32 and cpu.n_points == 500
    assert cpu.pointnet_dims == (32, 64, 128, 256)


def test_overrides_and_replace():
    cfg = ModelConfig.preset("tiny", no_vae=True, pose_hidden=[8, 8])
    assert cfg.no_vae and cfg.pose_hidden == (8, 8)
    assert cfg.replace(kl_weight=0.5).kl_weight == 0.5


def test_unknown_key_is_named():
    with pytest.raises(InputError, match="'latnet_dim'"):
        ModelConfig.from_dict({"latnet_dim": 3})
    with pytest.raises(InputError, match="'bogus'"):
        ModelConfig.preset("tiny", bogus=1)
    with pytest.raises(InputError, match="'huge'"):
        ModelConfig.preset("huge")


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("latent_dim", 0, "positive integer"),
        ("latent_dim", "64", "positive integer"),
        ("no_vae", "yes", "true or false"),
        ("pointnet_dims", [16, 16], "at least 3"),
        ("pointnet_dims", [16, -1, 4], "positive integers"),
        ("cnn_dims", [8], "at least 2"),
        ("template", "cube", "ellipsoid"),
        ("template_axes", [1.0, 0.0, 1.0], "positive"),
        ("pool", "sum", "mean"),
        ("geo_pool", "sum", "mean"),
        ("pose_head", "voting", "global"),
        ("dense_points", 0, "positive integer"),
        ("confidence_weight", -0.1, ">= 0"),
        ("kl_weight", -1.0, ">= 0"),
        ("kl_weight", True, "a number"),
    ],
)
def test_bad_values_name_the_key(key, value, expected):
    with pytest.raises(InputError, match=f"'{key}'.*{expected}"):
        ModelConfig.from_dict({key: value})


def test_border_inputs_need_the_dense_head():
    with pytest.raises(InputError, match=r"'border_inputs'.*pose_head 'dense', got 'global'"):
        ModelConfig.from_dict({"border_inputs": True})
    assert ModelConfig.from_dict({"border_inputs": True, "pose_head": "dense"}).border_inputs


def test_dense_pixels_needs_the_dense_head():
    with pytest.raises(InputError, match=r"'dense_pixels'.*pose_head 'dense', got 'global'"):
        ModelConfig.from_dict({"dense_pixels": True})
    assert ModelConfig.from_dict({"dense_pixels": True, "pose_head": "dense"}).dense_pixels
