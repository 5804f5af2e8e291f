"""The post-network options as one value: defaults, presets, checks, records."""

import argparse

import pytest

from cass.errors import InputError
from cass.inference.pipeline import (
    BOX_MODES,
    REFINE_MODES,
    SCORE_MODES,
    TABLE_MODES,
    Pipeline,
)


def test_defaults_are_the_validated_pipeline_and_presets_switch_the_steps_off():
    assert Pipeline().settings() == {
        "refine": "auto",
        "score": "joint",
        "table": "snap",
        "box": "grow",
    }
    assert Pipeline.paper() == Pipeline("none", "detection", "none", "recon")
    assert Pipeline.network() == Pipeline("none", "joint", "none", "recon")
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


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("score", "best", "score='best'"),
        ("table", "floor", "table='floor'"),
        ("box", "tight", "box='tight'"),
        ("refine", "magic", "refine 'magic'"),
        ("refine", "auto:laptop", "refine 'auto:laptop'"),
        ("refine", "icp:", "give 'icp:cat1,cat2'"),
    ],
)
def test_a_bad_mode_is_refused_by_name_when_the_pipeline_is_made(field, value, message):
    with pytest.raises(InputError, match=message):
        Pipeline(**{field: value})
    with pytest.raises(InputError, match=message):
        Pipeline().replace(**{field: value})


def test_from_args_reads_the_four_command_line_options():
    args = argparse.Namespace(refine="icp:laptop", score="detection", table="level", box="recon")
    assert Pipeline.from_args(args) == Pipeline("icp:laptop", "detection", "level", "recon")


def test_a_pipeline_is_a_value():
    assert Pipeline() == Pipeline() and hash(Pipeline()) == hash(Pipeline())
    with pytest.raises(AttributeError):
        Pipeline().table = "none"
