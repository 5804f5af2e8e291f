"""The post-network options as one value: defaults, presets, checks, records."""

import argparse

import pytest

from cass.errors import InputError
from cass.inference.pipeline import (
    BOX_MODES,
    ENDS_MODES,
    REFINE_MODES,
    SCORE_MODES,
    SHAPE_MODES,
    TABLE_MODES,
    Pipeline,
    auto_score,
    auto_shape,
    parse_shape,
)


def test_defaults_are_the_validated_pipeline_and_presets_switch_the_steps_off():
    assert Pipeline().settings() == {
        "refine": "auto",
        "score": "joint",
        "table": "snap",
        "box": "grow",
        "shape": "auto",
        "ends": "auto",
    }
    assert Pipeline.paper() == Pipeline("none", "detection", "none", "recon", "network")
    assert Pipeline.network() == Pipeline("none", "joint", "none", "recon", "network")
    level = Pipeline().replace(table="level")
    assert level.table == "level" and level.box == "grow" and Pipeline().table == "snap"


def test_every_mode_of_each_option_is_accepted():
    for refine in ("auto", *REFINE_MODES, "icp:laptop", "icp-scale:mug,bottle"):
        assert Pipeline(refine=refine).refine == refine
    for score in SCORE_MODES:
        assert Pipeline(score=score).score == score
    for table in TABLE_MODES:
        assert Pipeline(table=table).table == table
    for box in BOX_MODES:
        assert Pipeline(box=box).box == box
    for shape in ("auto", *SHAPE_MODES, "fit:laptop", "fit:camera,mug"):
        assert Pipeline(shape=shape).shape == shape
    for ends in ("auto", *ENDS_MODES):
        assert Pipeline(ends=ends).ends == ends


def test_auto_score_ranks_precomputed_detections_by_their_own_scores():
    assert auto_score("precomputed") == "detection"
    assert auto_score("builtin") == auto_score("gt") == "joint"
    auto = Pipeline(score="auto")
    assert auto.for_segmenter("precomputed").score == "detection"
    assert auto.for_segmenter("gt") == auto.replace(score="joint")
    assert Pipeline(score="joint").for_segmenter("precomputed").score == "joint"  # as asked


def test_auto_shape_fits_the_cameras_and_laptops_a_model_has():
    six = ["bottle", "bowl", "camera", "can", "laptop", "mug"]
    assert auto_shape(six) == "fit:camera,laptop"
    assert auto_shape(["laptop", "mug"]) == "fit:laptop"
    assert auto_shape(["bottle", "mug"]) == "network"
    assert parse_shape("fit:laptop, camera", six) == ("fit", frozenset({5, 3}))
    assert parse_shape("fit", six) == ("fit", None) and parse_shape("network") == ("network", None)
    with pytest.raises(InputError, match="shape 'fit:plate': unknown category 'plate'"):
        parse_shape("fit:plate", six)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("score", "best", "score='best'"),
        ("table", "floor", "table='floor'"),
        ("box", "tight", "box='tight'"),
        ("refine", "magic", "refine 'magic'"),
        ("refine", "auto:laptop", "refine 'auto:laptop'"),
        ("refine", "icp:", "give 'icp:cat1,cat2'"),
        ("shape", "morph", "shape 'morph'"),
        ("shape", "network:laptop", "give 'fit:cat1,cat2'"),
        ("shape", "auto:laptop", "shape 'auto:laptop'"),
        ("ends", "coin", "ends='coin'"),
    ],
)
def test_a_bad_mode_is_refused_by_name_when_the_pipeline_is_made(field, value, message):
    with pytest.raises(InputError, match=message):
        Pipeline(**{field: value})
    with pytest.raises(InputError, match=message):
        Pipeline().replace(**{field: value})


def test_from_args_reads_the_six_command_line_options():
    args = argparse.Namespace(
        refine="icp:laptop",
        score="detection",
        table="level",
        box="recon",
        shape="fit",
        ends="depth",
    )
    assert Pipeline.from_args(args) == Pipeline(
        "icp:laptop", "detection", "level", "recon", "fit", "depth"
    )


def test_a_pipeline_is_a_value():
    assert Pipeline() == Pipeline() and hash(Pipeline()) == hash(Pipeline())
    with pytest.raises(AttributeError):
        Pipeline().table = "none"
