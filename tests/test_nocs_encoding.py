"""NOCS per-frame file encodings: exact round trips, the real datasets' quirks, bad files."""

import cv2
import numpy as np
import pytest

from cass.datasets.encoding import (
    CAMERA_NO_DEPTH,
    MetaLine,
    coord_from_png,
    coord_to_png,
    decode_png,
    depth_from_png,
    depth_to_png16,
    encode_png,
    format_meta,
    mask_from_png,
    mask_to_png,
    parse_meta,
)
from cass.errors import InputError


def test_depth_mm_round_trip_and_rounding(tmp_path):
    d = np.array([[0.0, 0.4004, 1.2346], [np.nan, 0.0005, 2.0]])
    mm = depth_to_png16(d)
    assert mm.dtype == np.uint16
    assert mm.tolist() == [[0, 400, 1235], [0, 0, 2000]]  # rint: 0.5 mm rounds to even
    path = tmp_path / "d.png"
    path.write_bytes(encode_png(mm))
    back = depth_from_png(decode_png(path))
    np.testing.assert_allclose(back, mm / 1000.0, atol=1e-7)


def test_camera_three_channel_depth_is_decoded_like_nocs():
    mm = np.array([[1234, CAMERA_NO_DEPTH], [0, 19990]])
    img = np.zeros((2, 2, 3), np.uint8)
    img[..., 1] = mm // 256
    img[..., 2] = mm % 256
    depth = depth_from_png(img)
    np.testing.assert_allclose(depth, [[1.234, 0.0], [0.0, 19.99]], rtol=1e-6)


def test_mask_background_255_and_0_and_channel_2():
    ids = np.array([[0, 3], [7, 0]])
    enc = mask_to_png(ids)
    assert enc.tolist() == [[255, 3], [7, 255]]
    three = np.stack([np.full_like(enc, 9), np.full_like(enc, 9), enc], -1)
    assert mask_from_png(three).tolist() == ids.tolist()
    # some Real test frames use 0 as background: 0 is never an instance id
    assert mask_from_png(np.where(enc == 255, 0, enc).astype(np.uint8)).tolist() == ids.tolist()


def test_coord_encoding_matches_the_nocs_reading_recipe():
    coord = np.array([[[0.1, -0.2, 0.3], [0, 0, 0]]], np.float32)
    valid = np.array([[True, False]])
    img = coord_to_png(coord, valid)
    # the NOCS recipe: reverse OpenCV channels, /255, z = 1 - z, - 0.5
    c = img[:, :, (2, 1, 0)] / 255.0
    c[..., 2] = 1 - c[..., 2]
    c -= 0.5
    np.testing.assert_allclose(c[0, 0], coord[0, 0], atol=0.5 / 255 + 1e-7)
    np.testing.assert_allclose(coord_from_png(img), c, atol=1e-6)
    assert img[0, 1].tolist() == [0, 0, 0]


def test_meta_both_formats_round_trip():
    camera = [MetaLine(1, 6, "03797390", "mug_a"), MetaLine(2, 0, "00000000", "box")]
    assert parse_meta(format_meta(camera)) == camera
    real = parse_meta("1 1 bottle_red_stanford_norm\n\n2 6 mug_daniel_norm\n")
    assert real == [
        MetaLine(1, 1, "", "bottle_red_stanford_norm"),
        MetaLine(2, 6, "", "mug_daniel_norm"),
    ]
    assert format_meta(real) == "1 1 bottle_red_stanford_norm\n2 6 mug_daniel_norm\n"


def test_meta_bad_line_names_file_and_line():
    with pytest.raises(InputError, match=r"x_meta.txt, line 2: 'one 1 a b'"):
        parse_meta("1 1 a b\none 1 a b\n", "x_meta.txt")
    with pytest.raises(InputError, match="line 1"):
        parse_meta("1 2\n", "m")


def test_corrupt_truncated_and_missing_png(tmp_path):
    good = encode_png(np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "trunc.png").write_bytes(good[: len(good) // 2])
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    (tmp_path / "empty.png").write_bytes(b"")
    for name in ("trunc.png", "junk.png", "empty.png"):
        with pytest.raises(InputError, match=name):
            decode_png(tmp_path / name)
    with pytest.raises(InputError, match="not found"):
        decode_png(tmp_path / "missing.png")
    (tmp_path / "ok.png").write_bytes(good)
    assert decode_png(tmp_path / "ok.png").shape == (8, 8, 3)


def test_encode_png_is_deterministic_and_cv2_compatible(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    assert encode_png(img) == encode_png(img.copy())
    (tmp_path / "a.png").write_bytes(encode_png(img))
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "a.png")), img)


def test_atomic_writes_get_normal_file_permissions(tmp_path):
    import os

    from cass.atomic import atomic_write_text

    atomic_write_text(tmp_path / "a" / "b.txt", "hello")
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a" / "b.txt").stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "a" / "b.txt").read_text() == "hello"
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["b.txt"]  # no temp file left
