"""SR datasets in their official layouts, and the rules for reading their images.

DIV2K (NTIRE 2017) and the NTIRE 2018 tracks, under one root folder::

    DIV2K_{train,valid}_HR/0801.png
    DIV2K_{train,valid}_LR_bicubic/X{2,3,4}/0801x{2,3,4}.png     bicubic x2, x3, x4
    DIV2K_{train,valid}_LR_x8/0801x8.png                          NTIRE 2018 track 1 (bicubic x8)
    DIV2K_{train,valid}_LR_mild/0801x4m.png                       track 2 (realistic mild x4)
    DIV2K_{train,valid}_LR_difficult/0801x4d.png                  track 3 (realistic difficult x4)
    DIV2K_{train,valid}_LR_wild/0801x4w1.png, 0801x4w2.png, ...   track 4 (realistic wild x4)

Images 0001-0800 are the training split, 0801-0900 the validation split. The mild, difficult and
wild inputs are NOT pixel-aligned with HR (``SRPair.aligned`` is False): register before a metric.

Benchmark sets (Set5, Set14, B100, Urban100) in the layout of the common test-set archives::

    Set5/HR/baby.png
    Set5/LR_bicubic/X4/babyx4.png

Reading rules (:func:`read_image`): pixels as stored (no EXIF rotation, no colour management, as
MATLAB's ``imread``); 8-bit only; see the function for grey, alpha, palette and 16-bit images. An empty,
truncated or corrupt file is refused naming the file (:class:`ImageReadError`), and so is an image too
small for its use (:class:`ImageTooSmallError`: ``min_size`` of :func:`read_image`, the scale and
patch checks of :func:`read_pair`), with its size and the size expected.
"""
from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
from PIL import Image, UnidentifiedImageError

Split = Literal["train", "valid"]
Degradation = Literal["bicubic_x2", "bicubic_x3", "bicubic_x4", "x8", "mild", "difficult", "wild"]

DIV2K_SPLIT_IDS: dict[str, range] = {"train": range(1, 801), "valid": range(801, 901)}
"""Official image ids of each split."""


@dataclass(frozen=True)
class DegradationLayout:
    """Where one DIV2K degradation lives: ``DIV2K_{split}_{folder}/{id:04d}{suffix}.png``."""

    folder: str
    suffix: str
    scale: int
    aligned: bool
    several: bool = False


DIV2K_DEGRADATIONS: dict[str, DegradationLayout] = {
    "bicubic_x2": DegradationLayout("LR_bicubic/X2", "x2", 2, aligned=True),
    "bicubic_x3": DegradationLayout("LR_bicubic/X3", "x3", 3, aligned=True),
    "bicubic_x4": DegradationLayout("LR_bicubic/X4", "x4", 4, aligned=True),
    "x8": DegradationLayout("LR_x8", "x8", 8, aligned=True),
    "mild": DegradationLayout("LR_mild", "x4m", 4, aligned=False),
    "difficult": DegradationLayout("LR_difficult", "x4d", 4, aligned=False),
    "wild": DegradationLayout("LR_wild", "x4w", 4, aligned=False, several=True),
}
"""NTIRE 2017 bicubic and NTIRE 2018 track 1-4 layouts; ``several``: numbered variants ``x4w1, x4w2, ...``."""

DIV2K_LAYOUT = (
    "expected the official DIV2K layout: DIV2K_{split}_HR/0801.png, "
    "DIV2K_{split}_LR_bicubic/X4/0801x4.png, DIV2K_{split}_LR_x8/0801x8.png, "
    "DIV2K_{split}_LR_mild/0801x4m.png, DIV2K_{split}_LR_difficult/0801x4d.png, "
    "DIV2K_{split}_LR_wild/0801x4w1.png"
)
_BENCHMARK_HELP = "expected <set>/HR/baby.png and <set>/LR_bicubic/X4/babyx4.png"


class ImageReadError(ValueError):
    """An image file is empty, truncated, corrupt or not an image (the message names the file)."""


class ImageTooSmallError(ValueError):
    """An image is smaller than its use needs (the message names the file, its size and the size expected)."""


@dataclass(frozen=True)
class SRPair:
    """One HR image and its LR input(s): ``lr_paths`` has one path, or several for NTIRE 2018 wild."""

    name: str
    hr_path: Path
    lr_paths: tuple[Path, ...]
    scale: int
    aligned: bool = True


def read_image(path: str | Path, *, keep_grey: bool = False, min_size: int | tuple[int, int] = 0,
               needed_for: str = "") -> np.ndarray:
    """Read an 8-bit image as uint8 ``(H, W, 3)`` RGB.

    Rules, by stored mode:

    * RGB: as stored. JPEG is decoded by Pillow (libjpeg); no EXIF rotation is applied.
    * grey (``L``, bilevel ``1``): replicated to 3 channels, or returned as ``(H, W)`` when
      ``keep_grey`` (then the benchmark grey convention applies: the grey level is Y).
    * alpha (``RGBA``, ``LA``, palette with transparency): accepted only if fully opaque, then dropped.
    * palette (``P``): converted to RGB (a grey palette still gives RGB, not grey).
    * 16-bit or float (``I;16``, ``I``, ``F``, 48-bit RGB PNG): refused; the SR protocols are 8-bit and
      Pillow would silently drop the low byte of 48-bit PNGs. Convert explicitly beforehand.
    * anything else (CMYK, multi-frame, premultiplied alpha): refused.

    ``min_size``: the smallest accepted ``(height, width)`` in pixels (an int for both sides; 0: any);
    ``needed_for`` says why, for the message (e.g. ``"x8 training (the pyramid's multiple)"``).

    Raises:
        FileNotFoundError: no such file.
        ImageReadError: an empty, truncated or corrupt file, or not an image (the file named).
        ImageTooSmallError: smaller than ``min_size`` (the file, its size and the size expected named).
        ValueError: an unsupported mode (see above), naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image {path} does not exist")
    if path.stat().st_size == 0:
        raise ImageReadError(f"image {path}: empty file (0 bytes); expected an 8-bit image file (PNG, JPEG, ...)")
    try:
        with Image.open(path) as image:
            _refuse_unsupported(image, path)
            image.load()  # decodes now, so that a truncated or corrupt file fails here, named
            if image.format == "PNG":
                _check_png_end(path)
            array = _to_array(image, path, keep_grey)
    except UnidentifiedImageError as error:
        raise ImageReadError(f"image {path}: not a readable image file ({error})") from None
    except (OSError, SyntaxError, EOFError, zlib.error) as error:
        raise ImageReadError(f"image {path}: truncated or corrupt image file ({type(error).__name__}: {error}); "
                             "expected a complete 8-bit image file") from None
    check_min_size(array.shape[:2], path, min_size, needed_for)
    return array


def check_min_size(shape: tuple[int, ...], path: str | Path, min_size: int | tuple[int, int],
                   needed_for: str = "") -> None:
    """Raise :class:`ImageTooSmallError` unless ``shape[:2] = (H, W)`` is at least ``min_size``
    (``(min_h, min_w)``, or an int for both); the message names ``path``, both sizes and ``needed_for``."""
    min_h, min_w = (min_size, min_size) if isinstance(min_size, int) else (int(min_size[0]), int(min_size[1]))
    height, width = int(shape[0]), int(shape[1])
    if height < min_h or width < min_w:
        why = f" for {needed_for}" if needed_for else ""
        raise ImageTooSmallError(f"image {path} is {width}x{height} px (width x height); expected at least "
                                 f"{min_w}x{min_h} px{why}")


def read_benchmark_image(path: str | Path) -> np.ndarray:
    """A benchmark-set image for scoring: uint8 ``(H, W, 3)``, or ``(H, W)`` for a grey image so that the
    benchmarks' grey convention holds (the grey level itself is Y, not the 16-235 conversion of grey RGB)."""
    return read_image(path, keep_grey=True)


def read_pair(pair: SRPair, *, patch: int = 0, keep_grey: bool = False) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The HR image and the LR image(s) of ``pair``, sizes checked, each as :func:`read_image` returns it.

    Checks, each naming the file, its size and what was expected: the HR image holds at least one LR
    pixel per side (``scale x scale`` px); every LR image holds a ``patch x patch`` training patch (LR
    pixels, ``patch = 0``: no patch check); for a pixel-aligned pair every LR image is exactly
    ``floor(HR / scale)`` per side (the HR cropped to a multiple of the scale, keeping its top-left corner).

    Raises:
        ImageReadError, ImageTooSmallError, ValueError: see above and :func:`read_image`.
    """
    scale = int(pair.scale)
    hr = read_image(pair.hr_path, keep_grey=keep_grey, min_size=scale, needed_for=f"x{scale} (one LR pixel)")
    lrs = []
    for lr_path in pair.lr_paths:
        lr = read_image(lr_path, keep_grey=keep_grey, min_size=max(int(patch), 1),
                        needed_for=f"a {patch}x{patch} LR training patch" if patch else "an LR image")
        expected = (hr.shape[0] // scale, hr.shape[1] // scale)
        if pair.aligned and lr.shape[:2] != expected:
            raise ValueError(f"LR image {lr_path} is {lr.shape[1]}x{lr.shape[0]} px; expected {expected[1]}x"
                             f"{expected[0]} px, 1/{scale} of its HR image {pair.hr_path} "
                             f"({hr.shape[1]}x{hr.shape[0]} px)")
        lrs.append(lr)
    return hr, tuple(lrs)


def find_div2k_root(data_dir: str | Path) -> Path | None:
    """The folder holding ``DIV2K_*_HR`` or ``DIV2K_*_LR_*`` folders: ``data_dir`` or ``data_dir/DIV2K``.

    Returns None when neither holds any; ``data_dir`` itself must exist.
    """
    base = Path(data_dir)
    if not base.is_dir():
        raise FileNotFoundError(f"data folder {base} does not exist")
    for candidate in (base, base / "DIV2K", base / "div2k"):
        if candidate.is_dir() and (
            any(candidate.glob("DIV2K_*_HR")) or any(candidate.glob("DIV2K_*_LR_*"))
        ):
            return candidate
    return None


def div2k_hr_path(root: str | Path, split: Split, image_id: int) -> Path:
    """``root/DIV2K_{split}_HR/{image_id:04d}.png`` (not checked for existence)."""
    return Path(root) / f"DIV2K_{_check_split(split)}_HR" / f"{image_id:04d}.png"


def div2k_pairs(
    root: str | Path,
    split: Split,
    degradation: Degradation,
    ids: Sequence[int] | None = None,
) -> list[SRPair]:
    """HR/LR pairs of one DIV2K split and degradation, sorted by id.

    ``ids``: image ids (e.g. ``range(801, 811)``); each must lie in the split's official range.
    Default: every HR image present in ``DIV2K_{split}_HR``. A missing HR or LR file raises
    ``FileNotFoundError`` naming the path and the expected layout.
    """
    root = Path(root)
    split = _check_split(split)
    layout = _degradation(degradation)
    chosen = _div2k_ids(root, split) if ids is None else _checked_ids(ids, split)
    lr_folder = root / f"DIV2K_{split}_{layout.folder}"
    if not lr_folder.is_dir():
        raise FileNotFoundError(f"DIV2K LR folder {lr_folder} does not exist: {DIV2K_LAYOUT}")
    pairs = []
    for image_id in chosen:
        hr_path = div2k_hr_path(root, split, image_id)
        if not hr_path.is_file():
            raise FileNotFoundError(f"DIV2K HR image {hr_path} does not exist: {DIV2K_LAYOUT}")
        pairs.append(
            SRPair(
                name=f"{image_id:04d}",
                hr_path=hr_path,
                lr_paths=_lr_paths(lr_folder, image_id, layout),
                scale=layout.scale,
                aligned=layout.aligned,
            )
        )
    return pairs


def benchmark_hr_paths(root_of_set: str | Path) -> list[Path]:
    """Sorted HR images ``<set>/HR/*.png`` of a benchmark set (e.g. ``.../Set5``)."""
    hr_folder = Path(root_of_set) / "HR"
    if not hr_folder.is_dir():
        raise FileNotFoundError(f"benchmark HR folder {hr_folder} does not exist: {_BENCHMARK_HELP}")
    paths = sorted(hr_folder.glob("*.png"))
    if not paths:
        raise FileNotFoundError(f"benchmark HR folder {hr_folder} holds no .png images: {_BENCHMARK_HELP}")
    return paths


def benchmark_pairs(root_of_set: str | Path, scale: int) -> list[SRPair]:
    """HR/LR pairs ``<set>/HR/<name>.png`` + ``<set>/LR_bicubic/X<s>/<name>x<s>.png``, sorted by name."""
    if int(scale) != scale or scale < 2:
        raise ValueError(f"benchmark_pairs: scale must be an integer >= 2, got {scale!r}")
    root = Path(root_of_set)
    lr_folder = root / "LR_bicubic" / f"X{scale}"
    if not lr_folder.is_dir():
        raise FileNotFoundError(f"benchmark LR folder {lr_folder} does not exist: {_BENCHMARK_HELP}")
    pairs = []
    for hr_path in benchmark_hr_paths(root):
        lr_path = lr_folder / f"{hr_path.stem}x{scale}.png"
        if not lr_path.is_file():
            raise FileNotFoundError(f"benchmark LR image {lr_path} does not exist: {_BENCHMARK_HELP}")
        pairs.append(SRPair(name=hr_path.stem, hr_path=hr_path, lr_paths=(lr_path,), scale=int(scale)))
    return pairs


def _lr_paths(lr_folder: Path, image_id: int, layout: DegradationLayout) -> tuple[Path, ...]:
    stem = f"{image_id:04d}{layout.suffix}"
    if not layout.several:
        path = lr_folder / f"{stem}.png"
        if not path.is_file():
            raise FileNotFoundError(f"DIV2K LR image {path} does not exist: {DIV2K_LAYOUT}")
        return (path,)
    pattern = re.compile(rf"{re.escape(stem)}(\d*)\.png")
    found = [(m.group(1), p) for p in lr_folder.iterdir() if (m := pattern.fullmatch(p.name))]
    if not found:
        raise FileNotFoundError(
            f"DIV2K LR images {lr_folder / (stem + '1.png')} ... do not exist: {DIV2K_LAYOUT}"
        )
    return tuple(p for _, p in sorted(found, key=lambda item: int(item[0] or 0)))


def _div2k_ids(root: Path, split: str) -> list[int]:
    hr_folder = root / f"DIV2K_{split}_HR"
    if not hr_folder.is_dir():
        raise FileNotFoundError(f"DIV2K HR folder {hr_folder} does not exist: {DIV2K_LAYOUT}")
    ids = sorted(int(p.stem) for p in hr_folder.glob("*.png") if re.fullmatch(r"\d{4}", p.stem))
    if not ids:
        raise FileNotFoundError(f"DIV2K HR folder {hr_folder} holds no NNNN.png images: {DIV2K_LAYOUT}")
    return _checked_ids(ids, split)


def _checked_ids(ids: Sequence[int], split: str) -> list[int]:
    allowed = DIV2K_SPLIT_IDS[split]
    chosen = sorted({int(i) for i in ids})
    outside = [i for i in chosen if i not in allowed]
    if outside:
        raise ValueError(
            f"DIV2K ids {outside[:5]} are not in the {split} split "
            f"({allowed.start:04d}-{allowed.stop - 1:04d})"
        )
    return chosen


def _check_split(split: str) -> str:
    if split not in DIV2K_SPLIT_IDS:
        raise ValueError(f"DIV2K split must be 'train' or 'valid', got {split!r}")
    return split


def _degradation(name: str) -> DegradationLayout:
    try:
        return DIV2K_DEGRADATIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown DIV2K degradation {name!r}; expected one of {sorted(DIV2K_DEGRADATIONS)}"
        ) from None


_PNG_END_CHUNK = b"IEND\xaeB`\x82"


def _check_png_end(path: Path) -> None:
    """Refuse a PNG without its final ``IEND`` chunk (cut after the pixel data, which Pillow accepts)."""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        handle.seek(max(0, size - 1024))
        if _PNG_END_CHUNK not in handle.read():
            raise OSError(f"no IEND chunk at the end of the file ({size} bytes): the PNG is truncated")


def _refuse_unsupported(image: Image.Image, path: Path) -> None:
    if getattr(image, "n_frames", 1) > 1:
        raise ValueError(f"image {path}: {image.n_frames} frames; expected a single still image")
    raw_modes = [tile.args[0] if isinstance(tile.args, tuple) else tile.args for tile in image.tile]
    if image.mode in ("I", "I;16", "I;16B", "I;16L", "I;16N", "F") or any(
        isinstance(raw, str) and ";16" in raw for raw in raw_modes
    ):
        raise ValueError(
            f"image {path}: {image.mode} with more than 8 bits per sample is not supported; "
            "the SR protocols are 8-bit: convert it to 8-bit explicitly first"
        )
    if image.mode not in ("1", "L", "LA", "P", "PA", "RGB", "RGBA"):
        raise ValueError(
            f"image {path}: mode {image.mode} is not supported; expected grey, palette or RGB(A), 8-bit"
        )


def _to_array(image: Image.Image, path: Path, keep_grey: bool) -> np.ndarray:
    mode = image.mode
    if mode == "P":
        mode = "RGBA" if "transparency" in image.info else "RGB"
        image = image.convert(mode)
    elif mode == "PA":
        mode = "RGBA"
        image = image.convert(mode)
    elif mode == "1":
        mode = "L"
        image = image.convert(mode)
    array = np.asarray(image, dtype=np.uint8)
    if mode in ("LA", "RGBA"):
        alpha = array[..., -1]
        if alpha.min() < 255:
            raise ValueError(
                f"image {path}: alpha channel is not fully opaque ({int((alpha < 255).sum())} pixels "
                "with alpha < 255); composite it onto a background explicitly first"
            )
        array = array[..., :-1]
        mode = mode[:-1]
    if mode == "L":
        array = array[..., 0] if array.ndim == 3 else array
        return array.copy() if keep_grey else np.repeat(array[..., None], 3, axis=2)
    return np.ascontiguousarray(array)
