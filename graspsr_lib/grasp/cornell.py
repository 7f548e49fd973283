"""The Cornell grasp detection dataset (thesis Section 2.3.1, Fig. 2.6): files, samples, statistics.

Layout of the original release (any subset of the numbered folders may be present)::

    <root>/01/pcd0100r.png       640x480 RGB image
    <root>/01/pcd0100cpos.txt    positive (graspable) rectangles, 4 lines ``x y`` per rectangle
    <root>/01/pcd0100cneg.txt    negative rectangles, same format (optional: absent = none)
    <root>/01/pcd0100d.tiff      float32 depth in metres (made by the GG-CNN tooling; optional)
    <root>/01/pcd0100.txt        point cloud, PCD v0.7 ASCII (used for depth when the tiff is absent)
    <root>/z.txt                 object map: ``image_id object_id description background`` lines

Corner convention of the rectangles: ``(N, 4, 2)`` arrays of ``(x, y)`` pixels, x right, y down,
origin at the top-left of the image; the edge p0->p1 is the gripper opening (``w``), p1->p2 runs along a
gripper plate (``h``). Rectangles with ``NaN`` corners (pcd0132cpos.txt, pcd0165cpos.txt) are dropped
whole and counted. See ``docs/protocols.md`` ("Cornell grasp dataset").

What is refused (never read as real data), naming the file and, for text files, the line:

* a rectangle corner that is infinite, or outside the corner bounds: ``x`` in ``[-W, 2 W]`` and ``y`` in
  ``[-H, 2 H]`` for a ``W x H`` image (:data:`CORNER_MARGIN`: one image size beyond each border; labels
  of grasps near the border may stick out of the image, never by more than that);
* a rectangle file whose number of corner lines is not a multiple of 4, or with a line that is not two
  numbers;
* an ``r.png`` or ``d.tiff`` that is empty, cannot be opened, is not a PNG / TIFF, is truncated, or has
  another size than :data:`IMAGE_SHAPE` (checked from the file headers when the dataset is listed, so a
  broken file is never recorded as part of a complete real source).
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import tifffile

IMAGE_SHAPE: tuple[int, int] = (480, 640)
"""``(height, width)`` of every Cornell image and depth map, in pixels."""

OBJECT_MAP_NAME = "z.txt"
_FOLDER_RE = re.compile(r"^\d{2}$")
_FILE_RE = re.compile(r"^pcd(\d{4})(r\.png|cpos\.txt|cneg\.txt|d\.tiff|\.txt)$")
CORNELL_LAYOUT = (
    "expected the Cornell layout: numbered folders 01..10, each holding pcdNNNNr.png, pcdNNNNcpos.txt, "
    "pcdNNNNcneg.txt and pcdNNNNd.tiff or the point cloud pcdNNNN.txt, with z.txt beside the folders"
)
_RECTANGLE_FORMAT = "4 lines per rectangle, each 'x y' (two floats, NaN allowed)"
CORNER_MARGIN = 1.0
"""Corner bounds, in image sizes beyond each border: ``x`` in ``[-m W, (1 + m) W]``, ``y`` likewise with ``H``."""
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


class CornellFormatError(ValueError):
    """A Cornell file or folder does not have the expected content or layout."""


def corner_bounds(image_shape: tuple[int, int] = IMAGE_SHAPE) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((x_min, x_max), (y_min, y_max))`` pixels a rectangle corner may take in an image of
    ``image_shape = (H, W)``: :data:`CORNER_MARGIN` image sizes beyond each border."""
    height, width = image_shape
    return ((-CORNER_MARGIN * width, (1 + CORNER_MARGIN) * width),
            (-CORNER_MARGIN * height, (1 + CORNER_MARGIN) * height))


def read_rectangles(path: Path, image_shape: tuple[int, int] = IMAGE_SHAPE) -> tuple[np.ndarray, int]:
    """Read a ``cpos.txt`` / ``cneg.txt`` file of an image of ``image_shape = (H, W)`` pixels.

    Returns:
        corners: float64 ``(N, 4, 2)`` ``(x, y)`` pixels of the rectangles without any ``NaN`` corner.
        n_nan_dropped: how many 4-line rectangles were dropped because a corner holds ``NaN``.

    Raises:
        CornellFormatError: a line without exactly two numbers, an infinite value, a corner outside
            :func:`corner_bounds`, or a line count not a multiple of 4; the message names the file, the line
            number and what was expected.
    """
    path = Path(path)
    (x_min, x_max), (y_min, y_max) = corner_bounds(image_shape)
    bounds = (f"x in [{x_min:g}, {x_max:g}] and y in [{y_min:g}, {y_max:g}] px "
              f"for a {image_shape[1]}x{image_shape[0]} image")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise CornellFormatError(f"{path}: cannot be read as text ({error}); expected {_RECTANGLE_FORMAT}") from None
    points: list[tuple[float, float]] = []
    last_line_no = 0
    for line_no, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        last_line_no = line_no
        if len(fields) != 2:
            raise CornellFormatError(
                f"{path}:{line_no}: found {len(fields)} fields {line.strip()!r}; expected {_RECTANGLE_FORMAT}"
            )
        try:
            x, y = float(fields[0]), float(fields[1])
        except ValueError:
            raise CornellFormatError(
                f"{path}:{line_no}: not a number in {line.strip()!r}; expected {_RECTANGLE_FORMAT}"
            ) from None
        if math.isinf(x) or math.isinf(y):
            raise CornellFormatError(f"{path}:{line_no}: infinite corner {line.strip()!r}; expected finite "
                                     f"pixels ({bounds}) or NaN for a rectangle to drop")
        if not (math.isnan(x) or x_min <= x <= x_max) or not (math.isnan(y) or y_min <= y <= y_max):
            raise CornellFormatError(f"{path}:{line_no}: corner {line.strip()!r} is far outside the image; "
                                     f"expected {bounds}")
        points.append((x, y))
    if len(points) % 4:
        raise CornellFormatError(
            f"{path}:{last_line_no}: {len(points)} corner lines is not a multiple of 4; expected {_RECTANGLE_FORMAT}"
        )
    corners = np.asarray(points, dtype=np.float64).reshape(-1, 4, 2)
    finite = np.isfinite(corners).all(axis=(1, 2))
    return corners[finite], int((~finite).sum())


def check_png_file(path: Path, shape: tuple[int, int] = IMAGE_SHAPE) -> None:
    """Refuse an ``r.png`` that is empty, unreadable, not a PNG, truncated (no final ``IEND`` chunk) or not
    ``shape = (H, W)`` pixels, from its first and last bytes only (no decoding).

    Raises:
        CornellFormatError: naming the file and what was expected.
    """
    path = Path(path)
    expected = f"expected a {shape[1]}x{shape[0]} RGB PNG"
    head, tail, size = _head_and_tail(path, 24, len(_PNG_END), expected)
    if not head.startswith(_PNG_SIGNATURE) or head[12:16] != b"IHDR":
        raise CornellFormatError(f"{path}: not a PNG file ({size} bytes); {expected}")
    if tail != _PNG_END:
        raise CornellFormatError(f"{path}: truncated PNG ({size} bytes, no final IEND chunk); {expected}")
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if (height, width) != tuple(shape):
        raise CornellFormatError(f"{path}: image is {width}x{height}; {expected}")


def check_tiff_file(path: Path, shape: tuple[int, int] = IMAGE_SHAPE) -> None:
    """Refuse a ``d.tiff`` that is empty, unreadable, not a TIFF, truncated (its image data reach past the
    end of the file) or not one ``shape = (H, W)`` plane, from its header only (no decoding).

    Raises:
        CornellFormatError: naming the file and what was expected.
    """
    path = Path(path)
    expected = f"expected a float32 {shape[1]}x{shape[0]} depth TIFF (metres)"
    head, _, size = _head_and_tail(path, 4, 0, expected)
    if head not in _TIFF_SIGNATURES:
        raise CornellFormatError(f"{path}: not a TIFF file ({size} bytes); {expected}")
    try:
        with tifffile.TiffFile(path) as tiff:
            page = tiff.pages[0]
            page_shape = tuple(int(n) for n in page.shape)
            data_end = max((o + n for o, n in zip(page.dataoffsets, page.databytecounts)), default=0)
    except Exception as error:  # tifffile raises several types for a broken header
        raise CornellFormatError(f"{path}: unreadable TIFF ({type(error).__name__}: {error}); {expected}") from None
    if page_shape != tuple(shape):
        raise CornellFormatError(f"{path}: depth of shape {page_shape}; {expected}")
    if data_end > size:
        raise CornellFormatError(f"{path}: truncated TIFF ({size} bytes, image data up to byte {data_end}); {expected}")


def read_depth_tiff(path: Path, shape: tuple[int, int] | None = IMAGE_SHAPE) -> np.ndarray:
    """float32 ``(H, W)`` depth in metres from a TIFF; ``shape`` (``None``: any) is checked.

    Raises:
        CornellFormatError: an empty, unreadable, truncated or non-TIFF file, or another shape (file named).
    """
    path = Path(path)
    expected = "expected a float32 depth TIFF (metres)" + (f" of {shape[1]}x{shape[0]}" if shape else "")
    if not path.is_file():
        raise FileNotFoundError(f"depth image {path} does not exist; {expected}")
    if path.stat().st_size == 0:
        raise CornellFormatError(f"{path}: empty file (0 bytes); {expected}")
    try:
        depth = np.asarray(tifffile.imread(path), dtype=np.float32)
    except Exception as error:  # tifffile raises several types for broken files
        raise CornellFormatError(f"{path}: unreadable TIFF ({type(error).__name__}: {error}); {expected}") from None
    if depth.ndim != 2 or (shape is not None and depth.shape != tuple(shape)):
        raise CornellFormatError(f"{path}: depth of shape {depth.shape}; {expected}")
    return depth


def _head_and_tail(path: Path, n_head: int, n_tail: int, expected: str) -> tuple[bytes, bytes, int]:
    """The first ``n_head`` and last ``n_tail`` bytes of ``path`` and its size; empty or unreadable refused."""
    try:
        size = path.stat().st_size
        if size == 0:
            raise CornellFormatError(f"{path}: empty file (0 bytes); {expected}")
        with open(path, "rb") as handle:
            head = handle.read(n_head)
            tail = b""
            if n_tail:
                handle.seek(max(0, size - n_tail))
                tail = handle.read(n_tail)
    except OSError as error:
        raise CornellFormatError(f"{path}: cannot be read ({error.strerror or error}); {expected}") from None
    return head, tail, size


def read_object_map(path: Path) -> dict[int, tuple[int, str]]:
    """Read ``z.txt``: image id -> ``(object id, object description)``.

    The file has several lines per image (``image_id object_id description background``); the unique
    ``(image id, object id)`` pairs are used.

    Raises:
        CornellFormatError: a line without 4 fields or with non-integer ids (file and line named), or an
            image id mapped to more than one object id.
    """
    path = Path(path)
    mapping: dict[int, tuple[int, str]] = {}
    for line_no, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        expected = "expected 'image_id object_id description background'"
        if len(fields) != 4:
            raise CornellFormatError(f"{path}:{line_no}: found {len(fields)} fields {line.strip()!r}; {expected}")
        try:
            image_id, object_id = int(fields[0]), int(fields[1])
        except ValueError:
            raise CornellFormatError(f"{path}:{line_no}: non-integer id in {line.strip()!r}; {expected}") from None
        known = mapping.setdefault(image_id, (object_id, fields[2]))
        if known[0] != object_id:
            raise CornellFormatError(
                f"{path}:{line_no}: image {image_id} maps to objects {known[0]} and {object_id}; "
                "expected exactly one object per image"
            )
    return mapping


def read_pcd_depth(
    path: Path, shape: tuple[int, int] = IMAGE_SHAPE, *, inpaint: bool = True
) -> np.ndarray:
    """Depth image from a Cornell point cloud ``pcdNNNN.txt`` (PCD v0.7 ASCII), float32 ``shape`` metres.

    This is the GG-CNN tooling's rule (the one that made the released ``d.tiff`` files): each point row
    ``x y z rgb index`` sets pixel ``(index // width, index % width)`` to the Euclidean norm of
    ``(x, y, z)`` in millimetres divided by 1000; pixels without a point are holes (0). With ``inpaint``
    the holes are filled by ``cv2.inpaint`` (Navier-Stokes, radius 1) on a 1-pixel reflected border,
    the values scaled into [-1, 1] for OpenCV and back.

    Raises:
        CornellFormatError: no ``DATA ascii`` header line, missing ``x y z index`` fields, a row with the
            wrong number of fields or non-numeric text, or an index outside the image (file and line named).
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    fields = ["x", "y", "z", "rgb", "index"]
    data_start = None
    for line_no, line in enumerate(lines, start=1):
        words = line.split()
        if words[:1] == ["FIELDS"]:
            fields = words[1:]
        elif words[:1] == ["DATA"]:
            if words[1:] != ["ascii"]:
                raise CornellFormatError(f"{path}:{line_no}: {line.strip()!r}; expected 'DATA ascii'")
            data_start = line_no
            break
    if data_start is None:
        raise CornellFormatError(f"{path}: no 'DATA ascii' header line; expected a PCD v0.7 ASCII point cloud")
    missing = [name for name in ("x", "y", "z", "index") if name not in fields]
    if missing:
        raise CornellFormatError(f"{path}: FIELDS {' '.join(fields)} lacks {missing}; expected 'x y z rgb index'")
    columns = [fields.index(name) for name in ("x", "y", "z", "index")]
    body = lines[data_start:]
    try:
        table = (
            np.loadtxt(body, dtype=np.float64, ndmin=2, comments=None)
            if any(line.strip() for line in body)
            else np.empty((0, len(fields)))
        )
    except ValueError:
        raise _pcd_row_error(path, body, data_start, fields) from None
    if table.shape[1] != len(fields):
        raise _pcd_row_error(path, body, data_start, fields)
    points = table.reshape(-1, len(fields))[:, columns]
    index = points[:, 3].astype(np.int64)
    height, width = shape
    bad = np.flatnonzero((index < 0) | (index >= height * width))
    if bad.size:
        line_no = data_start + [n for n, line in enumerate(body, start=1) if line.split()][bad[0]]
        raise CornellFormatError(f"{path}:{line_no}: point index {index[bad[0]]} outside a {width}x{height} image")
    depth = np.zeros(height * width, dtype=np.float64)
    depth[index] = np.linalg.norm(points[:, :3], axis=1) / 1000.0
    depth = depth.reshape(height, width).astype(np.float32)
    return inpaint_depth(depth) if inpaint else depth


def _pcd_row_error(path: Path, body: Sequence[str], data_start: int, fields: Sequence[str]) -> CornellFormatError:
    """The error for the first malformed point row of a PCD body (the lines after ``DATA ascii``)."""
    for line_no, line in enumerate(body, start=data_start + 1):
        words = line.split()
        if words and len(words) != len(fields):
            return CornellFormatError(
                f"{path}:{line_no}: found {len(words)} values; expected {len(fields)} ({' '.join(fields)})"
            )
        if not all(_is_number(word) for word in words):
            return CornellFormatError(f"{path}:{line_no}: not a number in {line.strip()!r}")
    return CornellFormatError(f"{path}: point rows unreadable; expected {len(fields)} numbers per row")


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def inpaint_depth(depth: np.ndarray, missing_value: float = 0.0) -> np.ndarray:
    """Fill holes (``== missing_value`` or non-finite) of a float ``(H, W)`` depth map with ``cv2.inpaint``.

    GG-CNN tooling's procedure: 1-pixel ``BORDER_DEFAULT`` border, values scaled by the maximum absolute
    depth into [-1, 1], Navier-Stokes inpainting with radius 1, border removed, scale undone.
    """
    depth = np.where(np.isfinite(depth), depth, missing_value).astype(np.float32)
    padded = cv2.copyMakeBorder(depth, 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    mask = (padded == missing_value).astype(np.uint8)
    scale = float(np.abs(padded).max())
    if not mask.any() or scale == 0.0:
        return depth
    filled = cv2.inpaint(padded / scale, mask, 1, cv2.INPAINT_NS)
    return (filled[1:-1, 1:-1] * scale).astype(np.float32)


@dataclass(frozen=True)
class CornellSample:
    """One Cornell image with its labels.

    Attributes:
        image_id: the ``NNNN`` of ``pcdNNNN``.
        object_id, object_name: from ``z.txt``.
        folder: the numbered folder holding the files.
        positives, negatives: float64 ``(P, 4, 2)`` / ``(Q, 4, 2)`` corners in pixels, NaN rectangles removed.
        positives_nan_dropped, negatives_nan_dropped: NaN rectangles dropped from the ``cpos`` / ``cneg`` file.
    """

    image_id: int
    object_id: int
    object_name: str
    folder: Path
    rgb_path: Path
    depth_path: Path | None
    pcd_path: Path | None
    positives: np.ndarray
    negatives: np.ndarray
    positives_nan_dropped: int
    negatives_nan_dropped: int

    @property
    def nan_dropped(self) -> int:
        """NaN rectangles dropped from this image's ``cpos`` and ``cneg`` files together."""
        return self.positives_nan_dropped + self.negatives_nan_dropped

    def load_rgb(self) -> np.ndarray:
        """uint8 ``(480, 640, 3)`` RGB image (channel order R, G, B)."""
        bgr = cv2.imread(str(self.rgb_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CornellFormatError(f"{self.rgb_path}: cannot be read as an image; expected a 640x480 RGB PNG")
        if bgr.shape[:2] != IMAGE_SHAPE:
            raise CornellFormatError(
                f"{self.rgb_path}: image is {bgr.shape[1]}x{bgr.shape[0]}; expected 640x480"
            )
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def load_depth(self) -> np.ndarray:
        """float32 ``(480, 640)`` depth in metres: the ``d.tiff`` when present, else from the point cloud."""
        if self.depth_path is not None:
            depth, source = read_depth_tiff(self.depth_path, shape=None), self.depth_path
        elif self.pcd_path is not None:
            depth, source = read_pcd_depth(self.pcd_path), self.pcd_path
        else:
            raise FileNotFoundError(
                f"pcd{self.image_id:04d} in {self.folder}: neither pcd{self.image_id:04d}d.tiff nor "
                f"pcd{self.image_id:04d}.txt present; {CORNELL_LAYOUT}"
            )
        if depth.shape != IMAGE_SHAPE:
            raise CornellFormatError(f"{source}: depth of shape {depth.shape}; expected {IMAGE_SHAPE}")
        return depth


def sample_files(sample: CornellSample) -> list[Path]:
    """The files one sample is read from: the RGB image, the depth (``d.tiff`` and/or point cloud) and the
    ``cpos`` / ``cneg`` rectangle files that exist."""
    stem = sample.folder / f"pcd{sample.image_id:04d}"
    files = [sample.rgb_path, *(p for p in (sample.depth_path, sample.pcd_path) if p is not None)]
    return files + [p for p in (Path(f"{stem}cpos.txt"), Path(f"{stem}cneg.txt")) if p.is_file()]


class CornellDataset(Sequence[CornellSample]):
    """The Cornell images under one root, sorted by image id.

    Build it with :meth:`from_root`. Indexing gives :class:`CornellSample`; ``image_ids`` and
    ``object_ids`` are int64 ``(N,)`` arrays aligned with the samples (the inputs of the splits).
    """

    def __init__(self, root: Path, samples: Sequence[CornellSample]) -> None:
        self.root = Path(root)
        self.samples: tuple[CornellSample, ...] = tuple(sorted(samples, key=lambda s: s.image_id))
        self.image_ids = np.array([s.image_id for s in self.samples], dtype=np.int64)
        self.object_ids = np.array([s.object_id for s in self.samples], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> CornellSample:  # type: ignore[override]
        return self.samples[index]

    def __iter__(self) -> Iterator[CornellSample]:
        return iter(self.samples)

    @classmethod
    def from_root(
        cls, root: Path, *, object_map_path: Path | None = None, require_depth: bool = True
    ) -> CornellDataset:
        """List every image under ``root`` (numbered folders), reading its rectangles and object.

        Args:
            root: folder holding the numbered folders ``01``..``10`` (any subset).
            object_map_path: ``z.txt``; default ``root/z.txt``, else a ``z.txt`` inside a numbered folder.
            require_depth: raise when an image has neither ``d.tiff`` nor the point cloud ``.txt``.

        Raises:
            FileNotFoundError: no numbered folder, no ``z.txt``, or an image lacking ``r.png``/``cpos.txt``
                (or depth, with ``require_depth``); the message names the path and the expected layout.
            CornellFormatError: malformed rectangle or object-map files (a corner out of bounds included),
                an empty, truncated or wrong-size ``r.png`` / ``d.tiff``, or an image absent from ``z.txt``.
        """
        root = Path(root)
        folders = _numbered_folders(root)
        objects = read_object_map(object_map_path or _find_object_map(root, folders))
        samples = [
            _make_sample(folder, image_id, files, objects, require_depth)
            for folder in folders
            for image_id, files in sorted(_group_files(folder).items())
        ]
        seen: dict[int, Path] = {}
        for sample in samples:
            if sample.image_id in seen:
                raise CornellFormatError(
                    f"pcd{sample.image_id:04d} appears in {seen[sample.image_id]} and {sample.folder}; "
                    "expected each image id once"
                )
            seen[sample.image_id] = sample.folder
        return cls(root, samples)


def load_cornell(
    root: Path, *, object_map_path: Path | None = None, require_depth: bool = True
) -> CornellDataset:
    """Shorthand for :meth:`CornellDataset.from_root`."""
    return CornellDataset.from_root(root, object_map_path=object_map_path, require_depth=require_depth)


def find_cornell_root(data_dir: Path) -> Path | None:
    """The Cornell root within a data-dir: ``data_dir/cornell`` or ``data_dir`` itself, else ``None``.

    A candidate qualifies when it holds at least one numbered folder (``01``..``10``).
    """
    for candidate in (Path(data_dir) / "cornell", Path(data_dir)):
        if candidate.is_dir() and any(p.is_dir() and _FOLDER_RE.match(p.name) for p in candidate.iterdir()):
            return candidate
    return None


def opening_widths_px(corners: np.ndarray) -> np.ndarray:
    """Gripper opening ``w`` of ``(N, 4, 2)`` rectangles, ``(N,)`` pixels: the mean length of the opening
    edges p0->p1 and p3->p2 (as ``rectangles.corners_to_grasp``; equal for true rectangles)."""
    corners = np.asarray(corners, dtype=np.float64)
    p0, p1, p2, p3 = (corners[..., i, :] for i in range(4))
    return 0.5 * (np.linalg.norm(p1 - p0, axis=-1) + np.linalg.norm(p2 - p3, axis=-1))


def cornell_statistics(dataset: Sequence[CornellSample]) -> dict[str, float | int]:
    """Counts of a Cornell dataset and the opening widths of its positive rectangles.

    Keys: ``images``, ``objects``, ``positive_rectangles``, ``negative_rectangles``,
    ``nan_rectangles_dropped``, ``images_with_nan_dropped``, ``opening_width_px_median``,
    ``opening_width_px_p95`` (percentiles over all positives, pixels; NaN when there are none).
    """
    positives = [s.positives for s in dataset]
    widths = opening_widths_px(np.concatenate(positives)) if positives else np.empty(0)
    median, p95 = (np.percentile(widths, [50, 95]) if widths.size else (math.nan, math.nan))
    return {
        "images": len(dataset),
        "objects": len({s.object_id for s in dataset}),
        "positive_rectangles": int(sum(len(s.positives) for s in dataset)),
        "negative_rectangles": int(sum(len(s.negatives) for s in dataset)),
        "nan_rectangles_dropped": int(sum(s.nan_dropped for s in dataset)),
        "images_with_nan_dropped": int(sum(s.nan_dropped > 0 for s in dataset)),
        "opening_width_px_median": float(median),
        "opening_width_px_p95": float(p95),
    }


def _numbered_folders(root: Path) -> list[Path]:
    if not root.is_dir():
        raise FileNotFoundError(f"Cornell root {root} is not a folder; {CORNELL_LAYOUT}")
    folders = sorted(p for p in root.iterdir() if p.is_dir() and _FOLDER_RE.match(p.name))
    if not folders:
        raise FileNotFoundError(f"Cornell root {root} holds no numbered folder (01..10); {CORNELL_LAYOUT}")
    return folders


def _find_object_map(root: Path, folders: Sequence[Path]) -> Path:
    candidates = [root / OBJECT_MAP_NAME, *(folder / OBJECT_MAP_NAME for folder in folders)]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"no object map {OBJECT_MAP_NAME} at {root / OBJECT_MAP_NAME} nor in a numbered folder; {CORNELL_LAYOUT}"
    )


def _group_files(folder: Path) -> dict[int, dict[str, Path]]:
    grouped: dict[int, dict[str, Path]] = {}
    for path in folder.iterdir():
        match = _FILE_RE.match(path.name)
        if match and path.is_file():
            grouped.setdefault(int(match.group(1)), {})[match.group(2)] = path
    return grouped


def _make_sample(
    folder: Path,
    image_id: int,
    files: dict[str, Path],
    objects: dict[int, tuple[int, str]],
    require_depth: bool,
) -> CornellSample:
    stem = folder / f"pcd{image_id:04d}"
    for suffix in ("r.png", "cpos.txt"):
        if suffix not in files:
            raise FileNotFoundError(f"{stem}{suffix} missing while other files of pcd{image_id:04d} exist; {CORNELL_LAYOUT}")
    depth_path, pcd_path = files.get("d.tiff"), files.get(".txt")
    if require_depth and depth_path is None and pcd_path is None:
        raise FileNotFoundError(f"{stem}d.tiff and {stem}.txt both missing (no depth); {CORNELL_LAYOUT}")
    if image_id not in objects:
        raise CornellFormatError(f"{stem}r.png: image {image_id} absent from {OBJECT_MAP_NAME}; expected one object")
    check_png_file(files["r.png"])
    if depth_path is not None:
        check_tiff_file(depth_path)
    positives, nan_pos = read_rectangles(files["cpos.txt"])
    if "cneg.txt" in files:
        negatives, nan_neg = read_rectangles(files["cneg.txt"])
    else:
        negatives, nan_neg = np.empty((0, 4, 2)), 0
    object_id, object_name = objects[image_id]
    return CornellSample(
        image_id=image_id,
        object_id=object_id,
        object_name=object_name,
        folder=folder,
        rgb_path=files["r.png"],
        depth_path=depth_path,
        pcd_path=pcd_path,
        positives=positives,
        negatives=negatives,
        positives_nan_dropped=nan_pos,
        negatives_nan_dropped=nan_neg,
    )
