"""DIV2K / NTIRE 2018 and benchmark-set layouts, and the image reading rules."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from graspsr_lib.sr.datasets import (
    DIV2K_DEGRADATIONS,
    benchmark_hr_paths,
    benchmark_pairs,
    div2k_pairs,
    find_div2k_root,
    read_image,
)

OFFICIAL_LR_NAMES = {
    "bicubic_x2": "DIV2K_valid_LR_bicubic/X2/0801x2.png",
    "bicubic_x3": "DIV2K_valid_LR_bicubic/X3/0801x3.png",
    "bicubic_x4": "DIV2K_valid_LR_bicubic/X4/0801x4.png",
    "x8": "DIV2K_valid_LR_x8/0801x8.png",
    "mild": "DIV2K_valid_LR_mild/0801x4m.png",
    "difficult": "DIV2K_valid_LR_difficult/0801x4d.png",
}


def _touch(root: Path, relative: str) -> Path:
    path = root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.touch()
    return path


@pytest.fixture()
def fake_div2k(tmp_path: Path) -> Path:
    """Empty files in the official layout for validation images 0801 and 0802."""
    for image_id in (801, 802):
        _touch(tmp_path, f"DIV2K_valid_HR/{image_id:04d}.png")
        for relative in OFFICIAL_LR_NAMES.values():
            _touch(tmp_path, relative.replace("0801", f"{image_id:04d}"))
        for variant in (1, 2, 3, 4, 10):
            _touch(tmp_path, f"DIV2K_valid_LR_wild/{image_id:04d}x4w{variant}.png")
    _touch(tmp_path, "DIV2K_valid_LR_wild/0801x4m.png")  # a stray file of another track
    return tmp_path


@pytest.mark.parametrize("degradation", sorted(OFFICIAL_LR_NAMES))
def test_div2k_official_names(fake_div2k: Path, degradation: str) -> None:
    pairs = div2k_pairs(fake_div2k, "valid", degradation)  # type: ignore[arg-type]
    assert [p.name for p in pairs] == ["0801", "0802"]
    first = pairs[0]
    assert first.hr_path == fake_div2k / "DIV2K_valid_HR" / "0801.png"
    assert first.lr_paths == (fake_div2k / OFFICIAL_LR_NAMES[degradation],)
    assert first.scale == {"bicubic_x2": 2, "bicubic_x3": 3, "x8": 8}.get(degradation, 4)
    assert first.aligned == (degradation not in ("mild", "difficult"))


def test_div2k_wild_lists_every_numbered_variant(fake_div2k: Path) -> None:
    (pair,) = div2k_pairs(fake_div2k, "valid", "wild", ids=[802])
    assert [p.name for p in pair.lr_paths] == [f"0802x4w{v}.png" for v in (1, 2, 3, 4, 10)]
    assert pair.scale == 4 and not pair.aligned


def test_div2k_missing_files_name_the_path_and_layout(fake_div2k: Path) -> None:
    (fake_div2k / "DIV2K_valid_LR_mild" / "0802x4m.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"0802x4m\.png.*official DIV2K layout"):
        div2k_pairs(fake_div2k, "valid", "mild")
    with pytest.raises(FileNotFoundError, match=r"DIV2K_valid_HR.0803\.png"):
        div2k_pairs(fake_div2k, "valid", "x8", ids=[803])
    with pytest.raises(FileNotFoundError, match=r"DIV2K_train_HR"):
        div2k_pairs(fake_div2k, "train", "bicubic_x2")


def test_div2k_bad_arguments(fake_div2k: Path) -> None:
    with pytest.raises(ValueError, match=r"\[1\].*valid split \(0801-0900\)"):
        div2k_pairs(fake_div2k, "valid", "x8", ids=[1])
    with pytest.raises(ValueError, match="unknown DIV2K degradation"):
        div2k_pairs(fake_div2k, "valid", "unknown")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="split"):
        div2k_pairs(fake_div2k, "test", "x8")  # type: ignore[arg-type]


def test_div2k_reference_subset(sr_reference: Path) -> None:
    root = find_div2k_root(sr_reference)
    assert root == sr_reference / "DIV2K"
    (pair,) = div2k_pairs(root, "train", "bicubic_x2")
    assert pair.name == "0004" and pair.scale == 2
    assert pair.lr_paths == (root / "DIV2K_train_LR_bicubic" / "X2" / "0004x2.png",)
    hr, lr = read_image(pair.hr_path), read_image(pair.lr_paths[0])
    assert hr.shape == (1344, 2040, 3) and lr.shape == (672, 1020, 3)
    with pytest.raises(FileNotFoundError, match="0001.png"):
        div2k_pairs(root, "train", "bicubic_x2", ids=[1, 4])


def test_find_div2k_root(tmp_path: Path) -> None:
    assert find_div2k_root(tmp_path) is None
    _touch(tmp_path, "DIV2K/DIV2K_train_LR_x8/0001x8.png")
    assert find_div2k_root(tmp_path) == tmp_path / "DIV2K"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        find_div2k_root(tmp_path / "nowhere")


def test_degradation_table_matches_ntire_2018_tracks() -> None:
    assert {name: (d.folder, d.suffix, d.scale) for name, d in DIV2K_DEGRADATIONS.items()} == {
        "bicubic_x2": ("LR_bicubic/X2", "x2", 2),
        "bicubic_x3": ("LR_bicubic/X3", "x3", 3),
        "bicubic_x4": ("LR_bicubic/X4", "x4", 4),
        "x8": ("LR_x8", "x8", 8),
        "mild": ("LR_mild", "x4m", 4),
        "difficult": ("LR_difficult", "x4d", 4),
        "wild": ("LR_wild", "x4w", 4),
    }


def test_benchmark_pairs_on_set5(sr_reference: Path) -> None:
    root = sr_reference / "Set5"
    pairs = benchmark_pairs(root, 4)
    assert [p.name for p in pairs] == ["baby", "bird", "butterfly", "head", "woman"]
    assert pairs[0].hr_path == root / "HR" / "baby.png"
    assert pairs[0].lr_paths == (root / "LR_bicubic" / "X4" / "babyx4.png",)
    for pair in pairs:
        hr, lr = read_image(pair.hr_path), read_image(pair.lr_paths[0])
        assert lr.shape == (hr.shape[0] // 4, hr.shape[1] // 4, 3)
    assert len(benchmark_hr_paths(root)) == 5


def test_benchmark_missing_parts_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"LR_bicubic.X4.*<set>/HR/baby\.png"):
        benchmark_pairs(tmp_path, 4)
    _touch(tmp_path, "HR/baby.png")
    _touch(tmp_path, "LR_bicubic/X4/birdx4.png")
    with pytest.raises(FileNotFoundError, match=r"babyx4\.png"):
        benchmark_pairs(tmp_path, 4)
    with pytest.raises(FileNotFoundError, match=r"HR"):
        benchmark_hr_paths(tmp_path / "Set14")
    with pytest.raises(ValueError, match="scale"):
        benchmark_pairs(tmp_path, 1)


def _save(tmp_path: Path, name: str, image: Image.Image, **kwargs: object) -> Path:
    path = tmp_path / name
    image.save(path, **kwargs)
    return path


def test_read_rgb_and_grey(tmp_path: Path) -> None:
    pixels = np.random.default_rng(0).integers(0, 256, (6, 7, 3), dtype=np.uint8)
    rgb = read_image(_save(tmp_path, "rgb.png", Image.fromarray(pixels)))
    assert rgb.dtype == np.uint8 and np.array_equal(rgb, pixels)
    grey_path = _save(tmp_path, "grey.png", Image.fromarray(pixels[..., 0]))
    assert np.array_equal(read_image(grey_path), np.repeat(pixels[..., :1], 3, axis=2))
    assert np.array_equal(read_image(grey_path, keep_grey=True), pixels[..., 0])
    assert read_image(_save(tmp_path, "rgb2.png", Image.fromarray(pixels)), keep_grey=True).ndim == 3
    bilevel = _save(tmp_path, "bw.png", Image.fromarray(pixels[..., 0] > 127))
    assert set(np.unique(read_image(bilevel, keep_grey=True))) <= {0, 255}


def test_read_alpha_only_when_opaque(tmp_path: Path) -> None:
    pixels = np.random.default_rng(1).integers(0, 256, (5, 5, 4), dtype=np.uint8)
    pixels[..., 3] = 255
    opaque = _save(tmp_path, "opaque.png", Image.fromarray(pixels, mode="RGBA"))
    assert np.array_equal(read_image(opaque), pixels[..., :3])
    grey_alpha = _save(tmp_path, "la.png", Image.fromarray(pixels[..., [0, 3]], mode="LA"))
    assert np.array_equal(read_image(grey_alpha, keep_grey=True), pixels[..., 0])
    pixels[2, 3, 3] = 254
    translucent = _save(tmp_path, "translucent.png", Image.fromarray(pixels, mode="RGBA"))
    with pytest.raises(ValueError, match=r"translucent\.png.*not fully opaque \(1 pixels"):
        read_image(translucent)


def test_read_palette_converts_to_rgb(tmp_path: Path) -> None:
    pixels = np.random.default_rng(2).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    palette_image = Image.fromarray(pixels).quantize(colors=16)
    expected = np.asarray(palette_image.convert("RGB"))
    path = _save(tmp_path, "palette.png", palette_image)
    assert Image.open(path).mode == "P"
    assert np.array_equal(read_image(path), expected)
    used_index = int(np.asarray(palette_image)[0, 0])
    transparent = _save(tmp_path, "palette_t.png", palette_image, transparency=used_index)
    with pytest.raises(ValueError, match="not fully opaque"):
        read_image(transparent)


def test_read_refuses_16_bit(tmp_path: Path) -> None:
    pixels = np.random.default_rng(3).integers(0, 65536, (4, 5, 3), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "rgb16.png"), pixels)
    cv2.imwrite(str(tmp_path / "grey16.png"), pixels[..., 0])
    for name in ("rgb16.png", "grey16.png"):
        with pytest.raises(ValueError, match=rf"{name}.*more than 8 bits"):
            read_image(tmp_path / name)


def test_read_refuses_other_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing.png"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "notes.png").write_text("not an image")
    with pytest.raises(ValueError, match=r"notes\.png.*not a readable image"):
        read_image(tmp_path / "notes.png")
    cmyk = _save(tmp_path, "cmyk.jpg", Image.new("CMYK", (4, 4)))
    with pytest.raises(ValueError, match=r"cmyk\.jpg.*mode CMYK"):
        read_image(cmyk)
    frames = [Image.new("L", (4, 4), v) for v in (0, 128)]
    animated = _save(tmp_path, "anim.gif", frames[0], save_all=True, append_images=frames[1:])
    with pytest.raises(ValueError, match=r"anim\.gif.*2 frames"):
        read_image(animated)


# --- Broken and too-small images name the file (issue 10, item 7) ---------------------------------------------


def _png_bytes(shape: tuple[int, ...], seed: int = 0) -> bytes:
    import io

    buffer = io.BytesIO()
    Image.fromarray(np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


@pytest.mark.parametrize("cut", ["empty", "header", "half", "before_end"])
def test_truncated_png_is_refused_naming_the_file(tmp_path: Path, cut: str) -> None:
    from graspsr_lib.sr.datasets import ImageReadError

    data = _png_bytes((40, 40, 3))
    keep = {"empty": 0, "header": 30, "half": len(data) // 2, "before_end": len(data) - 12}[cut]
    path = tmp_path / "0801.png"
    path.write_bytes(data[:keep])
    with pytest.raises(ImageReadError, match=r"0801\.png: (empty file|not a readable|truncated or corrupt)"):
        read_image(path)
    assert issubclass(ImageReadError, ValueError)  # callers (the CLI) that catch ValueError report it cleanly
    path.write_bytes(data)
    assert read_image(path).shape == (40, 40, 3)


def test_corrupt_png_data_is_refused_naming_the_file(tmp_path: Path) -> None:
    from graspsr_lib.sr.datasets import ImageReadError

    data = bytearray(_png_bytes((40, 40, 3)))
    data[len(data) // 2: len(data) // 2 + 64] = bytes(64)
    path = tmp_path / "baby.png"
    path.write_bytes(bytes(data))
    with pytest.raises(ImageReadError, match=r"baby\.png: truncated or corrupt"):
        read_image(path)


def test_min_size_names_the_file_its_size_and_the_size_expected(tmp_path: Path) -> None:
    from graspsr_lib.sr.datasets import ImageTooSmallError

    path = tmp_path / "0001.png"
    path.write_bytes(_png_bytes((5, 6, 3)))
    assert read_image(path, min_size=5).shape == (5, 6, 3)
    with pytest.raises(ImageTooSmallError, match=r"0001\.png is 6x5 px \(width x height\); expected at least "
                                                 r"8x8 px for the x8 pyramid"):
        read_image(path, min_size=8, needed_for="the x8 pyramid")
    with pytest.raises(ImageTooSmallError, match=r"expected at least 7x4 px"):  # (height, width) = (4, 7)
        read_image(path, min_size=(4, 7))
    assert read_image(path, min_size=(5, 6)).shape == (5, 6, 3)


def test_read_pair_checks_scale_patch_and_alignment_naming_files(tmp_path: Path) -> None:
    from graspsr_lib.sr.datasets import ImageTooSmallError, SRPair, read_pair

    hr_path, lr_path = tmp_path / "HR" / "baby.png", tmp_path / "LR_bicubic" / "X4" / "babyx4.png"
    for path, shape in ((hr_path, (40, 48, 3)), (lr_path, (10, 12, 3))):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(_png_bytes(shape))
    pair = SRPair("baby", hr_path, (lr_path,), 4)
    hr, (lr,) = read_pair(pair, patch=10)
    assert hr.shape == (40, 48, 3) and lr.shape == (10, 12, 3)
    with pytest.raises(ImageTooSmallError, match=r"babyx4\.png is 12x10 px .*at least 11x11 px for a 11x11 LR"):
        read_pair(pair, patch=11)
    lr_path.write_bytes(_png_bytes((10, 11, 3)))
    with pytest.raises(ValueError, match=r"babyx4\.png is 11x10 px; expected 12x10 px, 1/4 of its HR image .*"
                                         r"baby\.png \(48x40 px\)"):
        read_pair(pair)
    hr_path.write_bytes(_png_bytes((3, 40, 3)))
    with pytest.raises(ImageTooSmallError, match=r"baby\.png is 40x3 px .*at least 4x4 px for x4"):
        read_pair(pair)
    unaligned = SRPair("baby", tmp_path / "HR" / "baby.png", (lr_path,), 4, aligned=False)
    hr_path.write_bytes(_png_bytes((40, 48, 3)))
    assert read_pair(unaligned)[1][0].shape == (10, 11, 3)  # mild / difficult inputs are not size-checked


def test_too_small_div2k_image_names_the_file(tmp_path: Path) -> None:
    from graspsr_lib.sr import experiments as ex
    from graspsr_lib.sr.datasets import ImageTooSmallError

    for split, image_id, shape in (("train", 1, (6, 7, 3)), ("valid", 801, (48, 48, 3))):
        folder = tmp_path / f"DIV2K_{split}_HR"
        folder.mkdir()
        (folder / f"{image_id:04d}.png").write_bytes(_png_bytes(shape))
    with pytest.raises(ImageTooSmallError, match=r"DIV2K_train_HR/0001\.png is 7x6 px .*at least 8x8 px"):
        ex.load_sr_data(tmp_path, n_train=0, n_eval=1, seed=0)
    (tmp_path / "DIV2K_train_HR" / "0001.png").write_bytes(_png_bytes((16, 16, 3)))
    (tmp_path / "DIV2K_valid_HR" / "0801.png").write_bytes(_png_bytes((32, 48, 3)))
    with pytest.raises(ImageTooSmallError, match=r"DIV2K_valid_HR/0801\.png is 48x32 px .*at least 40x40 px "
                                                 r"for evaluation images"):
        ex.load_sr_data(tmp_path, n_train=0, n_eval=1, seed=0)
