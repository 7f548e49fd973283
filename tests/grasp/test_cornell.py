"""Cornell loader: the reference subset, bad inputs, the point-cloud depth route, the drawing helper."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from graspsr_lib.grasp.cornell import (  # noqa: E402
    CornellDataset,
    CornellFormatError,
    cornell_statistics,
    find_cornell_root,
    inpaint_depth,
    opening_widths_px,
    read_object_map,
    read_pcd_depth,
    read_rectangles,
)
from graspsr_lib.grasp.draw import draw_grasps  # noqa: E402

SUBSET_IDS = list(range(100, 149))


@pytest.fixture(scope="module")
def subset(cornell_reference: Path) -> CornellDataset:
    return CornellDataset.from_root(cornell_reference)


def _count_blocks(path: Path) -> tuple[int, int]:
    """(rectangles, rectangles with a NaN corner) counted from the raw text, independently of the loader."""
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    blocks = [lines[i : i + 4] for i in range(0, len(lines), 4)]
    return len(blocks), sum(any("nan" in line.lower() for line in block) for block in blocks)


def test_reference_subset_counts(subset: CornellDataset, cornell_reference: Path) -> None:
    assert subset.image_ids.tolist() == SUBSET_IDS
    assert len(set(subset.object_ids.tolist())) == 13
    assert set(subset.object_ids.tolist()) == set(range(26, 39))
    assert (subset[0].object_id, subset[0].object_name) == (26, "Remote_Controller")
    n_pos = n_neg = n_nan = 0
    for sample in subset:
        stem = cornell_reference / "01" / f"pcd{sample.image_id:04d}"
        pos, pos_nan = _count_blocks(Path(f"{stem}cpos.txt"))
        neg, neg_nan = _count_blocks(Path(f"{stem}cneg.txt"))
        assert sample.positives.shape == (pos - pos_nan, 4, 2)
        assert sample.negatives.shape == (neg - neg_nan, 4, 2)
        n_pos, n_neg, n_nan = n_pos + pos - pos_nan, n_neg + neg - neg_nan, n_nan + pos_nan + neg_nan
    stats = cornell_statistics(subset)
    assert stats["images"] == 49 and stats["objects"] == 13
    assert (stats["positive_rectangles"], stats["negative_rectangles"]) == (n_pos, n_neg) == (227, 142)
    assert stats["nan_rectangles_dropped"] == n_nan == 2
    assert stats["images_with_nan_dropped"] == 1
    assert 20 < stats["opening_width_px_median"] < stats["opening_width_px_p95"] < 150


def test_pcd0132_nan_rectangles_dropped_and_counted(subset: CornellDataset, cornell_reference: Path) -> None:
    path = cornell_reference / "01" / "pcd0132cpos.txt"
    total, with_nan = _count_blocks(path)
    assert (total, with_nan) == (5, 2)
    corners, dropped = read_rectangles(path)
    assert dropped == 2 and corners.shape == (3, 4, 2) and np.isfinite(corners).all()
    # Blocks 3 and 4 of the file hold NaN: the kept ones are blocks 1, 2 and 5, in order.
    assert corners[0, 0].tolist() == [283.0, 286.999]
    assert corners[1, 0].tolist() == [270.0, 288.92]
    assert corners[2, 0].tolist() == [233.0, 289.772]
    sample = subset[SUBSET_IDS.index(132)]
    assert (sample.positives_nan_dropped, sample.negatives_nan_dropped, sample.nan_dropped) == (2, 0, 2)
    assert sum(s.nan_dropped for s in subset if s.image_id != 132) == 0


def test_rgb_and_depth_load(subset: CornellDataset) -> None:
    sample = subset[0]
    rgb = sample.load_rgb()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    # load_rgb returns RGB order: the channels equal OpenCV's BGR reversed.
    assert np.array_equal(rgb, cv2.imread(str(sample.rgb_path))[..., ::-1])
    depth = sample.load_depth()
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert np.isfinite(depth).all() and 0.0 < depth.min() and depth.max() < 3.0


def test_opening_width_is_the_p0_p1_edge() -> None:
    rectangle = np.array([[[10.0, 10.0], [40.0, 10.0], [40.0, 20.0], [10.0, 20.0]]])
    assert opening_widths_px(rectangle).tolist() == [30.0]


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_rectangle_file_with_odd_line_count(tmp_path: Path) -> None:
    path = _write(tmp_path / "pcd0100cpos.txt", "1 2\n3 4\n5 6\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cpos\.txt:3: .*multiple of 4.*'x y'"):
        read_rectangles(path)
    _write(path, "1 2\n\n3 4\n5 6\n\n")  # blank lines are skipped; the last corner line is named
    with pytest.raises(CornellFormatError, match=r"pcd0100cpos\.txt:4: 3 corner lines"):
        read_rectangles(path)


def test_rectangle_file_with_text(tmp_path: Path) -> None:
    path = _write(tmp_path / "pcd0100cpos.txt", "1 2\nabc def\n5 6\n7 8\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cpos\.txt:2: not a number"):
        read_rectangles(path)


def test_rectangle_file_with_wrong_field_count(tmp_path: Path) -> None:
    path = _write(tmp_path / "pcd0100cneg.txt", "1 2\n3 4\n5 6 7\n7 8\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cneg\.txt:3: found 3 fields"):
        read_rectangles(path)


def _tiny_root(tmp_path: Path, cornell_reference: Path, ids: tuple[int, ...] = (100, 101)) -> Path:
    """A copy of a few reference images (tmp_path only) with a z.txt of their lines."""
    root = tmp_path / "cornell"
    (root / "01").mkdir(parents=True)
    for image_id in ids:
        for suffix in ("r.png", "cpos.txt", "cneg.txt", "d.tiff"):
            name = f"pcd{image_id:04d}{suffix}"
            shutil.copy(cornell_reference / "01" / name, root / "01" / name)
    lines = [l for l in (cornell_reference / "z.txt").read_text().splitlines() if int(l.split()[0]) in ids]
    _write(root / "z.txt", "\n".join(lines) + "\n")
    return root


def _synthetic_root(tmp_path: Path, ids: tuple[int, ...] = (100, 101)) -> Path:
    """A generated Cornell-layout folder holding images ``ids`` (no reference data needed: runs in CI)."""
    from tests.grasp.test_training import write_tiny_cornell

    root = write_tiny_cornell(tmp_path / "cornell")
    for path in (root / "01").iterdir():
        if int(path.name[3:7]) not in ids:
            path.unlink()
    lines = [l for l in (root / "z.txt").read_text().splitlines() if int(l.split()[0]) in ids]
    _write(root / "z.txt", "\n".join(lines) + "\n")
    return root


def test_tiny_copy_loads(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference)
    dataset = CornellDataset.from_root(root)
    assert dataset.image_ids.tolist() == [100, 101]
    (root / "z.txt").rename(root / "01" / "z.txt")  # an object map inside a numbered folder is found too
    assert CornellDataset.from_root(root).object_ids.tolist() == [26, 26]


def test_missing_image_names_the_file(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference)
    (root / "01" / "pcd0101r.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"pcd0101r\.png missing.*numbered folders"):
        CornellDataset.from_root(root)


def test_missing_positive_file_names_the_file(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference)
    (root / "01" / "pcd0100cpos.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"pcd0100cpos\.txt missing"):
        CornellDataset.from_root(root)


def test_malformed_annotation_inside_dataset(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference)
    _write(root / "01" / "pcd0101cneg.txt", "1 2\n3 4\n5 6\n")
    with pytest.raises(CornellFormatError, match=r"pcd0101cneg\.txt:3"):
        CornellDataset.from_root(root)


def test_wrong_data_dir(tmp_path: Path) -> None:
    (tmp_path / "images").mkdir()
    with pytest.raises(FileNotFoundError, match=rf"{tmp_path}.*no numbered folder.*01\.\.10"):
        CornellDataset.from_root(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"not a folder"):
        CornellDataset.from_root(tmp_path / "absent")
    assert find_cornell_root(tmp_path) is None


def test_find_cornell_root(tmp_path: Path) -> None:
    (tmp_path / "cornell" / "03").mkdir(parents=True)
    assert find_cornell_root(tmp_path) == tmp_path / "cornell"
    assert find_cornell_root(tmp_path / "cornell") == tmp_path / "cornell"


def test_object_map_missing_or_inconsistent(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference)
    (root / "z.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"z\.txt"):
        CornellDataset.from_root(root)
    _write(root / "z.txt", "0100 26 Remote_Controller pcdb_0001\n")
    with pytest.raises(CornellFormatError, match=r"image 101 absent from z\.txt"):
        CornellDataset.from_root(root)
    bad = _write(tmp_path / "z.txt", "0100 26 Remote pcdb_0001\n0100 26 Remote pcdb_0001\n0100 27 Stapler pcdb_0001\n")
    with pytest.raises(CornellFormatError, match=r"z\.txt:3: image 100 maps to objects 26 and 27"):
        read_object_map(bad)
    with pytest.raises(CornellFormatError, match=r"z\.txt:1: non-integer id"):
        read_object_map(_write(tmp_path / "z.txt", "01a0 26 Remote pcdb_0001\n"))


def test_object_map_uses_unique_pairs(cornell_reference: Path) -> None:
    mapping = read_object_map(cornell_reference / "z.txt")
    assert len(mapping) == 1035 and mapping[132] == (34, "Marker") and mapping[1034] == (281, "Large_Spoon")


PCD_HEADER = (
    "# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nTYPE F F F F U\n"
    "COUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
)


def _write_pcd(path: Path, xyz_mm: np.ndarray, index: np.ndarray) -> Path:
    rows = "".join(f"{x:.4f} {y:.4f} {z:.4f} 4.2108e+06 {i}\n" for (x, y, z), i in zip(xyz_mm, index))
    return _write(path, PCD_HEADER.format(n=len(index)) + rows)


def test_pcd_depth_at_its_pixels_and_holes_filled(tmp_path: Path) -> None:
    shape = (4, 5)
    index = np.array([i for i in range(20) if i not in (7, 13)])  # holes at (1, 2) and (2, 3)
    xyz = np.tile([300.0, 400.0, 1200.0], (len(index), 1))  # |(x, y, z)| = 1300 mm
    xyz[index == 0] = [0.0, 0.0, 800.0]
    path = _write_pcd(tmp_path / "pcd0100.txt", xyz, index)
    raw = read_pcd_depth(path, shape, inpaint=False)
    assert raw.dtype == np.float32 and raw.shape == shape
    assert raw[0, 0] == pytest.approx(0.8) and raw[3, 4] == pytest.approx(1.3)
    assert raw[1, 2] == 0.0 and raw[2, 3] == 0.0
    filled = read_pcd_depth(path, shape)
    assert np.array_equal(np.delete(filled.ravel(), [7, 13]), np.delete(raw.ravel(), [7, 13]))
    assert filled[1, 2] == pytest.approx(1.3, abs=0.05) and filled[2, 3] == pytest.approx(1.3, abs=0.05)


def test_inpaint_fills_a_constant_field_exactly() -> None:
    depth = np.full((6, 7), 1.25, dtype=np.float32)
    depth[2:4, 3] = 0.0
    depth[0, 0] = np.nan
    assert np.allclose(inpaint_depth(depth), 1.25, atol=1e-6)


def test_pcd_errors_name_file_and_line(tmp_path: Path) -> None:
    good = PCD_HEADER.format(n=2) + "1 2 3 0 0\n"
    path = _write(tmp_path / "pcd0100.txt", good + "1 2 3 0\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100\.txt:12: found 4 values; expected 5"):
        read_pcd_depth(path, (4, 5))
    _write(path, good + "1 2 x 0 1\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100\.txt:12: not a number"):
        read_pcd_depth(path, (4, 5))
    _write(path, good + "1 2 3 0 20\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100\.txt:12: point index 20 outside a 5x4 image"):
        read_pcd_depth(path, (4, 5))
    _write(path, "1 2 3 0 0\n")
    with pytest.raises(CornellFormatError, match=r"no 'DATA ascii'"):
        read_pcd_depth(path, (4, 5))


def test_dataset_uses_point_cloud_when_tiff_absent(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference, ids=(100,))
    (root / "01" / "pcd0100d.tiff").unlink()
    rows, cols = np.mgrid[0:480, 0:640]
    z_mm = 1000.0 + rows + cols / 2  # depth grows 1 mm per row and 0.5 mm per column
    keep = (rows % 2 == 0) & (cols % 8 == 0)  # points on a sparse grid, holes elsewhere
    body = "".join(f"0 0 {z:.1f} 0 {i}\n" for z, i in zip(z_mm[keep], np.flatnonzero(keep)))
    _write(root / "01" / "pcd0100.txt", PCD_HEADER.format(n=int(keep.sum())) + body)
    sample = CornellDataset.from_root(root)[0]
    assert sample.depth_path is None and sample.pcd_path == root / "01" / "pcd0100.txt"
    depth = sample.load_depth()
    assert depth.shape == (480, 640) and depth.dtype == np.float32 and np.isfinite(depth).all()
    assert np.allclose(depth[keep], z_mm[keep] / 1000.0, atol=1e-6)
    assert np.allclose(depth[~keep], z_mm[~keep] / 1000.0, atol=0.01)


def test_no_depth_source_is_an_error(tmp_path: Path, cornell_reference: Path) -> None:
    root = _tiny_root(tmp_path, cornell_reference, ids=(100,))
    (root / "01" / "pcd0100d.tiff").unlink()
    with pytest.raises(FileNotFoundError, match=r"pcd0100d\.tiff and .*pcd0100\.txt both missing"):
        CornellDataset.from_root(root)
    sample = CornellDataset.from_root(root, require_depth=False)[0]
    with pytest.raises(FileNotFoundError, match=r"neither pcd0100d\.tiff nor pcd0100\.txt"):
        sample.load_depth()


def test_draw_grasps_separates_opening_and_plate_edges() -> None:
    corners = np.array([[[10.0, 10.0], [40.0, 10.0], [40.0, 20.0], [10.0, 20.0]]])
    fig, ax = plt.subplots()
    opening, plates = draw_grasps(ax, corners, color="green", plate_color="red", linewidth=1.0)
    assert np.array_equal(np.array(opening.get_segments()), [[[10, 10], [40, 10]], [[40, 20], [10, 20]]])
    assert np.array_equal(np.array(plates.get_segments()), [[[40, 10], [40, 20]], [[10, 20], [10, 10]]])
    assert opening.get_linewidth()[0] == 1.0 and plates.get_linewidth()[0] == 2.0
    assert tuple(plates.get_color()[0]) != tuple(opening.get_color()[0])
    with pytest.raises(ValueError, match=r"expected \(N, 4, 2\)"):
        draw_grasps(ax, corners[0])
    plt.close(fig)


# --- Refused data (issue 10, item 7): broken image files and impossible corners name the file -----------------


def test_rectangle_corner_far_outside_the_image_is_refused_naming_file_and_line(tmp_path: Path) -> None:
    path = _write(tmp_path / "pcd0100cpos.txt", "10 20\n30 40\n-99999 1e9\n50 60\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cpos\.txt:3: corner '-99999 1e9' is far outside.*"
                                                 r"x in \[-640, 1280\] and y in \[-480, 960\]"):
        read_rectangles(path)
    # The bounds are one image size beyond each border, inclusive; NaN corners are still dropped, not refused.
    _write(path, "-640 -480\n1280 960\n0 0\n5 5\nnan 1\n2 3\n4 5\n6 7\n")
    corners, dropped = read_rectangles(path)
    assert corners.shape == (1, 4, 2) and dropped == 1
    _write(path, "0 0\n1 1\n2 2\n1280.5 3\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cpos\.txt:4: corner '1280\.5 3'"):
        read_rectangles(path)
    # The bounds follow the image size given.
    assert read_rectangles(_write(path, "0 0\n1 1\n2 2\n20 -5\n"), image_shape=(10, 10))[0].shape == (1, 4, 2)
    with pytest.raises(CornellFormatError, match=r":4: .*x in \[-10, 20\] and y in \[-10, 20\] px for a 10x10"):
        read_rectangles(_write(path, "0 0\n1 1\n2 2\n21 0\n"), image_shape=(10, 10))


def test_infinite_corner_is_refused_naming_file_and_line(tmp_path: Path) -> None:
    path = _write(tmp_path / "pcd0100cneg.txt", "1 2\n3 inf\n5 6\n7 8\n")
    with pytest.raises(CornellFormatError, match=r"pcd0100cneg\.txt:2: infinite corner '3 inf'"):
        read_rectangles(path)
    _write(path, "1 2\n3 4\n5 6\n1e999 8\n")  # overflows to inf
    with pytest.raises(CornellFormatError, match=r"pcd0100cneg\.txt:4: infinite corner"):
        read_rectangles(path)


def test_corner_far_outside_inside_a_dataset_stops_the_listing(tmp_path: Path) -> None:
    root = _synthetic_root(tmp_path)
    _write(root / "01" / "pcd0101cpos.txt", "-99999 1e9\n1 1\n2 2\n3 3\n")
    with pytest.raises(CornellFormatError, match=r"pcd0101cpos\.txt:1: corner '-99999 1e9'"):
        CornellDataset.from_root(root)


@pytest.mark.parametrize("name", ["pcd0101d.tiff", "pcd0101r.png"])
def test_zero_byte_image_or_depth_file_is_refused_naming_it(tmp_path: Path, name: str) -> None:
    root = _synthetic_root(tmp_path)
    (root / "01" / name).write_bytes(b"")
    with pytest.raises(CornellFormatError, match=rf"{name}: empty file \(0 bytes\)"):
        CornellDataset.from_root(root)


def test_truncated_or_foreign_image_files_are_refused_naming_them(tmp_path: Path) -> None:
    root = _synthetic_root(tmp_path)
    tiff, png = root / "01" / "pcd0101d.tiff", root / "01" / "pcd0101r.png"
    tiff_bytes, png_bytes = tiff.read_bytes(), png.read_bytes()
    tiff.write_bytes(tiff_bytes[: len(tiff_bytes) // 2])
    with pytest.raises(CornellFormatError, match=r"pcd0101d\.tiff: truncated TIFF"):
        CornellDataset.from_root(root)
    tiff.write_bytes(png_bytes)
    with pytest.raises(CornellFormatError, match=r"pcd0101d\.tiff: not a TIFF file"):
        CornellDataset.from_root(root)
    tiff.write_bytes(tiff_bytes)
    png.write_bytes(png_bytes[:-100])
    with pytest.raises(CornellFormatError, match=r"pcd0101r\.png: truncated PNG"):
        CornellDataset.from_root(root)
    png.write_bytes(tiff_bytes)
    with pytest.raises(CornellFormatError, match=r"pcd0101r\.png: not a PNG file"):
        CornellDataset.from_root(root)
    assert cv2.imwrite(str(png), np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(CornellFormatError, match=r"pcd0101r\.png: image is 64x48; expected a 640x480"):
        CornellDataset.from_root(root)
    png.write_bytes(png_bytes)
    assert CornellDataset.from_root(root).image_ids.tolist() == [100, 101]


def test_read_depth_tiff_names_the_file(tmp_path: Path, cornell_reference: Path) -> None:
    from graspsr_lib.grasp.cornell import read_depth_tiff

    good = cornell_reference / "01" / "pcd0100d.tiff"
    assert read_depth_tiff(good).shape == (480, 640)
    empty = tmp_path / "empty.tiff"
    empty.write_bytes(b"")
    with pytest.raises(CornellFormatError, match=r"empty\.tiff: empty file"):
        read_depth_tiff(empty)
    junk = tmp_path / "junk.tiff"
    junk.write_bytes(b"not a tiff at all")
    with pytest.raises(CornellFormatError, match=r"junk\.tiff: unreadable TIFF"):
        read_depth_tiff(junk)
    with pytest.raises(CornellFormatError, match=r"pcd0100d\.tiff: depth of shape \(480, 640\); .* of 10x10"):
        read_depth_tiff(good, shape=(10, 10))
