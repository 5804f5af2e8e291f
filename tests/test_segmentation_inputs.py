"""The builtin segmenter on bad or unusual input: a frame with no objects, frames of other
sizes than trained, depth with no valid value, and a checkpoint for other categories."""

import cv2
import numpy as np
import pytest
import torch

from cass.cli import main
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.inference.segmenters import make_segmenter
from cass.pretrained import segmenter_path
from cass.segmentation import BuiltinSegmenter
from cass.segmentation.export import export_segmenter
from cass.segmentation.inputs import InputConfig, check_frame, input_size_for
from cass.segmentation.model import NetConfig, SegNet
from cass.segmentation.postprocess import PostConfig

TINY_NET = {"widths": [4, 8, 8, 8, 8], "decoder": [8, 8, 8, 8], "head": 8, "out_stride": 4}


@pytest.fixture(scope="module")
def bundled():
    torch.set_num_threads(1)
    return BuiltinSegmenter.from_checkpoint(segmenter_path())


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """A generated 640x480 frame with objects: ``(rgb, depth)``."""
    root = tmp_path_factory.mktemp("seg_inputs")
    generate(
        GenerateConfig(out=str(root), split="val", frames=1, seed=5, frames_per_scene=1),
        progress=False,
    )
    rec = NocsDataset(root, "val")[0]
    return rec.color, rec.depth


def flat_table(h=480, w=640, seed=0):
    """A table top filling the frame (depth falling towards the bottom rows), no object."""
    rng = np.random.default_rng(seed)
    rows = np.arange(h, dtype=np.float32)[:, None]
    depth = np.broadcast_to(1.2 - 0.0012 * rows * 480 / h, (h, w)).astype(np.float32).copy()
    rgb = np.clip(np.array([150, 110, 80]) + rng.normal(0, 6, (h, w, 3)), 0, 255)
    return rgb.astype(np.uint8), depth


def tiny_checkpoint(path, categories, num_classes=None):
    cfg = NetConfig(**TINY_NET, num_classes=num_classes or len(categories))
    payload = {
        "model": SegNet(cfg).state_dict(),
        "net": cfg.to_dict(),
        "input": InputConfig(width=160, height=120).to_dict(),
        "post": PostConfig().to_dict(),
        "categories": list(categories),
        "score_threshold": 0.3,
    }
    export_segmenter(path, payload)
    return path


def resized(rgb, depth, w, h):
    return (
        cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA),
        cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST),
    )


def test_a_frame_with_no_objects_gives_no_detection(bundled):
    for rgb, depth in (flat_table(), (np.full((240, 320, 3), 128, np.uint8), np.ones((240, 320)))):
        assert bundled(rgb, depth) == []
        assert bundled(rgb, depth, score_threshold=0.05) == []


@pytest.mark.parametrize(
    ("width", "height"), [(640, 480), (1280, 720), (320, 240), (480, 640), (333, 257)]
)
def test_frames_of_other_sizes_give_masks_at_their_size(bundled, frame, width, height):
    rgb, depth = frame
    if width * 3 != height * 4:  # another aspect ratio: crop the middle to it, then resize
        H, W = depth.shape
        cw, ch = min(W, round(H * width / height)), min(H, round(W * height / width))
        y0, x0 = (H - ch) // 2, (W - cw) // 2
        rgb, depth = rgb[y0 : y0 + ch, x0 : x0 + cw], depth[y0 : y0 + ch, x0 : x0 + cw]
    rgb, depth = resized(np.ascontiguousarray(rgb), np.ascontiguousarray(depth), width, height)
    dets = bundled(rgb, depth, score_threshold=0.0)
    assert dets, "the generated frame's objects should give detections"
    for d in dets:
        assert d.mask.shape == (height, width) and d.mask.dtype == bool and d.mask.any()


def test_input_size_keeps_the_pixel_count_and_the_aspect():
    cfg = InputConfig()  # 320x240
    assert input_size_for(480, 640, cfg) == (240, 320)
    assert input_size_for(240, 320, cfg) == (240, 320)
    assert input_size_for(640, 480, cfg) == (320, 240)  # portrait
    for H, W in ((720, 1280), (257, 333), (60, 2000), (5, 7)):
        h, w = input_size_for(H, W, cfg)
        assert h % 4 == 0 and w % 4 == 0 and min(h, w) >= 32
        assert abs(np.log((w / h) / (W / H))) < 0.1 or min(h, w) == 32
        assert 0.9 < h * w / (320 * 240) < 1.1 or min(h, w) == 32


def test_extreme_sizes_are_handled(bundled, frame):
    rgb, depth = frame
    for w, h in ((2000, 60), (7, 5)):
        small_rgb, small_depth = resized(rgb, depth, w, h)
        dets = bundled(small_rgb, small_depth, score_threshold=0.0)
        assert all(d.mask.shape == (h, w) for d in dets)


def test_depth_without_a_valid_value_is_one_clear_error(bundled):
    rgb, depth = flat_table(120, 160)
    for bad in (np.zeros_like(depth), np.full_like(depth, np.nan), -depth):
        with pytest.raises(InputError, match=r"^depth: no valid \(positive\) depth value$"):
            bundled(rgb, bad)
    with pytest.raises(InputError, match="depth: expected float metres, got uint16"):
        check_frame(rgb, (depth * 1000).astype(np.uint16))


def test_nan_depth_is_missing_depth(bundled, frame):
    rgb, depth = frame
    holes = np.zeros(depth.shape, bool)
    holes[::3] = True
    with_nan, with_zero = np.where(holes, np.nan, depth), np.where(holes, 0.0, depth)
    a, b = bundled(rgb, with_nan, 0.0), bundled(rgb, with_zero, 0.0)
    assert [(d.class_id, d.score) for d in a] == [(d.class_id, d.score) for d in b]
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a, b, strict=True))
    _, checked = check_frame(rgb, with_nan)
    assert np.isfinite(checked).all() and checked.dtype == np.float32


def test_a_checkpoint_for_other_categories_is_refused(tmp_path):
    torch.set_num_threads(1)
    fine = tiny_checkpoint(tmp_path / "bottle_bowl.pt", ["bottle", "bowl"])
    seg = BuiltinSegmenter.from_checkpoint(fine)  # the first NOCS ids: their names agree
    assert all(1 <= d.class_id <= 2 for d in seg(*flat_table(120, 160), score_threshold=0.0))
    other = tiny_checkpoint(tmp_path / "bowl_mug.pt", ["bowl", "mug"])
    both = r"\['bowl', 'mug'\].*\['bottle', 'bowl', 'camera', 'can', 'laptop', 'mug'\]"
    with pytest.raises(InputError, match=f"segmenter checkpoint {other}: .*{both}"):
        BuiltinSegmenter.from_checkpoint(other)
    with pytest.raises(InputError, match=both):
        make_segmenter(f"builtin:{other}")
    short = tiny_checkpoint(tmp_path / "short.pt", ["bottle", "bowl"], num_classes=6)
    with pytest.raises(InputError, match=r"class ids 1\.\.6 stand for \['bottle', 'bowl'\]"):
        BuiltinSegmenter.from_checkpoint(short)


def test_cli_predict_names_the_bad_input(tmp_path, capsys):
    rgb, depth = flat_table(120, 160)
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "zero.png"), np.zeros(depth.shape, np.uint16))
    cv2.imwrite(str(tmp_path / "depth.png"), (depth * 1000).astype(np.uint16))
    args = ["predict", "--rgb", str(tmp_path / "rgb.png"), "--intrinsics", "camera"]
    out = ["--out", str(tmp_path / "out"), "--threads", "1", "--device", "cpu"]
    assert main([*args, "--depth", str(tmp_path / "zero.png"), *out]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err
        == f"cass predict: error: --depth {tmp_path / 'zero.png'}: no valid (positive) depth value"
    )
    other = tiny_checkpoint(tmp_path / "bowl_mug.pt", ["bowl", "mug"])
    segmenter = ["--segmenter", f"builtin:{other}"]
    assert main([*args, "--depth", str(tmp_path / "depth.png"), *segmenter, *out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "['bowl', 'mug']" in err and "'laptop'" in err
