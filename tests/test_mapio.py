"""ROS map_server / nav2 map files and PNG pictures."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from slamcore.grid import OccupancyGrid, load_ros_map, save_png, save_ros_map
from slamcore.grid.image import UNKNOWN_RGB, render_grid
from slamcore.grid.mapio import (
    MapMetadata,
    image_to_occupancy,
    load_ros_map_data,
    save_ros_map_data,
)


def random_grid(seed: int, width: int, height: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    grid = OccupancyGrid(0.05, width, height, (-1.234, 5.678))
    grid.log_odds[:] = rng.uniform(-4.0, 4.0, size=(height, width))
    grid.log_odds[rng.random((height, width)) < 0.25] = 0.0
    return grid


def classes(ros: np.ndarray) -> np.ndarray:
    """0 free, 1 occupied, 2 unknown, by the save thresholds 0.25 / 0.65."""
    ros = ros.astype(np.int16)
    return np.where(ros < 0, 2, np.where(ros <= 25, 0, np.where(ros >= 65, 1, 2)))


def read_pgm_by_hand(path: Path) -> np.ndarray:
    """Parse a binary PGM (P5, maxval 255) without Pillow; rows top to bottom."""
    data = path.read_bytes()
    fields, position = [], 0
    while len(fields) < 4:
        while data[position : position + 1].isspace():
            position += 1
        if data[position : position + 1] == b"#":
            position = data.index(b"\n", position) + 1
            continue
        end = position
        while not data[end : end + 1].isspace():
            end += 1
        fields.append(data[position:end])
        position = end
    assert fields[0] == b"P5" and fields[3] == b"255"
    width, height = int(fields[1]), int(fields[2])
    pixels = np.frombuffer(data, dtype=np.uint8, count=width * height, offset=position + 1)
    return pixels.reshape(height, width)


def write_map(folder: Path, pixels, mode="trinary", negate=0, occ=0.65, free=0.196, image=None):
    """Write a map YAML by hand around ``pixels`` (an array or a Pillow image)."""
    image = image or Image.fromarray(np.asarray(pixels, dtype=np.uint8), mode="L")
    name = "map.png" if image.mode in ("LA", "RGBA", "RGB") else "map.pgm"
    image.save(folder / name)
    text = (
        f"image: {name}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: {negate}\n"
        f"occupied_thresh: {occ}\nfree_thresh: {free}\nmode: {mode}\n"
    )
    (folder / "map.yaml").write_text(text)
    return folder / "map.yaml"


# ---------------------------------------------------------------- round trip


@pytest.mark.parametrize(("width", "height"), [(37, 23), (1, 1), (64, 3), (5, 101)])
def test_saved_and_reloaded_map_classifies_every_cell_the_same(tmp_path, width, height):
    grid = random_grid(width * height, width, height)
    yaml_path, image_path = save_ros_map(grid, tmp_path / "ward.yaml")
    assert image_path == tmp_path / "ward.pgm" and image_path.read_bytes()[:2] == b"P5"
    loaded = load_ros_map(yaml_path)
    assert loaded.shape == grid.shape
    assert loaded.origin == grid.origin and loaded.resolution == grid.resolution
    np.testing.assert_array_equal(classes(loaded.to_ros()), classes(grid.to_ros()))


def test_saved_map_reads_as_nav2_reads_it(tmp_path):
    """Expected classes computed here from the raw pixels with nav2's rule, not by the loader."""
    grid = random_grid(5, 29, 17)
    yaml_path, image_path = save_ros_map(grid, tmp_path / "ward.yaml")
    meta = yaml.safe_load(yaml_path.read_text())
    assert meta["image"] == "ward.pgm"  # relative to the YAML
    assert meta["mode"] == "trinary" and meta["negate"] == 0
    assert meta["origin"] == [grid.origin[0], grid.origin[1], 0.0]
    pixels = read_pgm_by_hand(image_path)
    assert set(np.unique(pixels).tolist()) <= {0, 205, 254}
    occ = (255.0 - pixels) / 255.0
    nav2 = np.where(occ > meta["occupied_thresh"], 100, np.where(occ < meta["free_thresh"], 0, -1))[
        ::-1
    ]  # the top image row is the highest y
    expected = classes(grid.to_ros())
    np.testing.assert_array_equal(classes(nav2), expected)
    np.testing.assert_array_equal(load_ros_map(yaml_path).to_ros(), nav2)
    # The unknown grey must stay unknown: 205 gives occ = 0.19608, not below free_thresh.
    assert not (50.0 / 255.0) < meta["free_thresh"]


def test_raw_mode_round_trips_every_value_exactly(tmp_path):
    values = np.arange(-1, 101, dtype=np.int8).reshape(6, 17)
    yaml_path, image_path = save_ros_map_data(values, 0.1, (0.0, 0.0), tmp_path / "raw.yaml",
                                              mode="raw")  # fmt: skip
    pixels = read_pgm_by_hand(image_path)[::-1]
    np.testing.assert_array_equal(pixels, np.where(values < 0, 255, values.astype(int)))
    data, meta = load_ros_map_data(yaml_path)
    assert meta.mode == "raw"
    np.testing.assert_array_equal(data, values)


def test_scale_mode_saves_png_with_transparent_unknown_and_reloads_within_a_percent(tmp_path):
    values = np.arange(-1, 101, dtype=np.int8).reshape(6, 17)
    yaml_path, image_path = save_ros_map_data(
        values, 0.1, (0.0, 0.0), tmp_path / "s.yaml", mode="scale", occupied_thresh=1.0,
        free_thresh=0.0,
    )  # fmt: skip
    assert image_path.suffix == ".png"
    data, _ = load_ros_map_data(yaml_path)
    assert np.all(data[values < 0] == -1)
    known = values >= 0
    assert np.max(np.abs(data[known].astype(int) - values[known])) <= 1


# ---------------------------------------------------------------- nav2 semantics, by hand


def test_trinary_pixels_follow_nav2_thresholds(tmp_path):
    pixels = [[0, 89, 90, 204, 205, 206, 254, 255]]
    # occ = (255 - v) / 255: 1.0, 0.651, 0.647, 0.2, 0.19608, 0.1922, 0.0039, 0.0
    expected = [[100, 100, -1, -1, -1, 0, 0, 0]]
    data, _ = load_ros_map_data(write_map(tmp_path, pixels))
    np.testing.assert_array_equal(data, expected)


def test_negate_swaps_black_and_white(tmp_path):
    pixels = [[0, 50, 205, 255]]
    # occ = v / 255: 0.0, 0.196, 0.804, 1.0
    data, _ = load_ros_map_data(write_map(tmp_path, pixels, negate=1))
    np.testing.assert_array_equal(data, [[0, -1, 100, 100]])


def test_scale_mode_is_linear_between_the_thresholds(tmp_path):
    pixels = [[0, 128, 150, 191, 192, 255]]
    # occ: 1.0, 0.498 -> rint(62.0) = 62, 0.4118 -> rint(40.4) = 40, 0.2510 -> rint(0.25) = 0,
    # 0.2471 < 0.25 -> 0, 0.0 -> 0
    data, _ = load_ros_map_data(write_map(tmp_path, pixels, mode="scale", free=0.25))
    np.testing.assert_array_equal(data, [[100, 62, 40, 0, 0, 0]])


def test_alpha_is_averaged_in_trinary_mode_and_means_unknown_in_scale_mode(tmp_path):
    grey_alpha = np.array([[[254, 255], [254, 0], [0, 128]]], dtype=np.uint8)
    image = Image.fromarray(grey_alpha, mode="LA")
    # trinary: shade = (3 * grey + alpha) / 4 / 255 -> occ 0.0029, 0.2529, 0.875
    data, _ = load_ros_map_data(write_map(tmp_path, None, image=image, free=0.25))
    np.testing.assert_array_equal(data, [[0, -1, 100]])
    data, _ = load_ros_map_data(write_map(tmp_path, None, image=image, mode="scale", free=0.25))
    np.testing.assert_array_equal(data, [[0, -1, -1]])


def test_colour_pixels_use_the_mean_of_red_green_and_blue(tmp_path):
    rgb = np.array([[[255, 0, 0], [255, 255, 0], [10, 20, 30]]], dtype=np.uint8)
    # occ = 1 - mean / 255: 0.667, 0.333, 0.922
    data, _ = load_ros_map_data(write_map(tmp_path, None, image=Image.fromarray(rgb, "RGB")))
    np.testing.assert_array_equal(data, [[100, -1, 100]])


def test_raw_mode_takes_pixel_values_and_ignores_negate(tmp_path):
    pixels = [[0, 37, 100, 101, 255]]
    data, _ = load_ros_map_data(write_map(tmp_path, pixels, mode="raw", negate=1))
    np.testing.assert_array_equal(data, [[0, 37, 100, -1, -1]])


def test_top_image_row_is_the_highest_y_and_origin_is_the_lower_left_pixel(tmp_path):
    pixels = np.full((3, 4), 254, dtype=np.uint8)
    pixels[0, 3] = 0  # top right pixel
    grid = load_ros_map(write_map(tmp_path, pixels))
    assert grid.shape == (3, 4)
    assert grid.to_ros()[2, 3] == 100 and np.count_nonzero(grid.to_ros() == 100) == 1
    x, y = grid.cell_to_world(3, 2)
    assert (x, y) == pytest.approx((0.35, 0.25))


def test_png_and_pgm_images_load_the_same(tmp_path):
    pixels = np.random.default_rng(2).choice([0, 205, 254], size=(9, 13)).astype(np.uint8)
    from_pgm, _ = load_ros_map_data(write_map(tmp_path, pixels))
    Image.fromarray(pixels, "L").save(tmp_path / "other.png")
    text = (tmp_path / "map.yaml").read_text().replace("map.pgm", "other.png")
    (tmp_path / "other.yaml").write_text(text)
    from_png, _ = load_ros_map_data(tmp_path / "other.yaml")
    np.testing.assert_array_equal(from_png, from_pgm)


def test_origin_yaw_is_kept_through_load_and_save(tmp_path):
    yaml_path = write_map(tmp_path, np.full((4, 6), 254, dtype=np.uint8))
    text = yaml_path.read_text().replace("[0.0, 0.0, 0.0]", "[1.5, -2.0, 0.5]")
    yaml_path.write_text(text)
    grid = load_ros_map(yaml_path)
    assert grid.origin == (1.5, -2.0) and grid.origin_yaw == 0.5
    x, y = grid.cell_to_world(0, 0)
    c, s = math.cos(0.5), math.sin(0.5)
    assert (x, y) == pytest.approx((1.5 + 0.05 * c - 0.05 * s, -2.0 + 0.05 * s + 0.05 * c))
    saved, _ = save_ros_map(grid, tmp_path / "again.yaml")
    assert yaml.safe_load(saved.read_text())["origin"] == [1.5, -2.0, 0.5]


def test_absolute_image_path_is_used_as_given(tmp_path):
    (tmp_path / "sub").mkdir()
    Image.fromarray(np.zeros((2, 2), dtype=np.uint8), "L").save(tmp_path / "sub" / "m.pgm")
    (tmp_path / "m.yaml").write_text(
        f"image: {tmp_path / 'sub' / 'm.pgm'}\nresolution: 0.5\norigin: [0, 0, 0]\n"
        "negate: false\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    data, meta = load_ros_map_data(tmp_path / "m.yaml")
    assert meta.mode == "trinary" and not meta.negate  # mode defaults to trinary
    assert np.all(data == 100)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("resolution: 0.1\n", ""), "missing key 'resolution'"),
        (lambda t: t.replace("mode: trinary", "mode: fancy"), "'mode' must be one of"),
        (lambda t: t.replace("[0.0, 0.0, 0.0]", "[0.0, 0.0]"), "'origin' must be"),
        (lambda t: t.replace("resolution: 0.1", "resolution: -1"), "'resolution' must be > 0"),
        (lambda t: t.replace("map.pgm", "gone.pgm"), "does not exist"),
        (lambda t: "just text", "must be a mapping"),
    ],
)
def test_bad_map_files_give_errors_that_name_the_problem(tmp_path, edit, message):
    yaml_path = write_map(tmp_path, [[0]])
    yaml_path.write_text(edit(yaml_path.read_text()))
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        load_ros_map(yaml_path)


def test_saving_rejects_inconsistent_thresholds_and_other_suffixes(tmp_path):
    grid = random_grid(1, 4, 4)
    with pytest.raises(ValueError, match="free_thresh < occupied_thresh"):
        save_ros_map(grid, tmp_path / "m.yaml", occupied_thresh=0.2, free_thresh=0.3)
    with pytest.raises(ValueError, match=r"\.yaml"):
        save_ros_map(grid, tmp_path / "m.pgm")


# ---------------------------------------------------------------- PNG pictures


def test_png_shows_free_white_occupied_black_unknown_grey_north_up_linear_in_log_odds(tmp_path):
    grid = OccupancyGrid(0.05, 3, 2)
    grid.log_odds[:] = [[grid.l_min, grid.l_max, 0.0], [0.0, 0.0, grid.l_max]]
    path = save_png(grid, tmp_path / "map.png")
    pixels = np.asarray(Image.open(path).convert("RGB"))
    assert pixels.shape == (2, 3, 3)
    assert tuple(pixels[1, 0]) == (255, 255, 255)  # bottom-left cell: surely free
    assert tuple(pixels[1, 1]) == (0, 0, 0)
    assert tuple(pixels[1, 2]) == UNKNOWN_RGB
    assert tuple(pixels[0, 2]) == (0, 0, 0)  # top-right cell: row 1 is drawn on top
    grid.log_odds[0, :2] = [grid.l_min / 2, grid.l_max / 2]  # half-way evidence
    pixels = np.asarray(render_grid(grid))
    assert tuple(pixels[1, 0]) == (230, 230, 230) and tuple(pixels[1, 1]) == (102, 102, 102)


def test_png_trinary_style_matches_the_pgm_and_crop_and_scale_work(tmp_path):
    grid = random_grid(9, 40, 10)
    grid.log_odds[:, :25] = 0.0
    _, image_path = save_ros_map(grid, tmp_path / "m.yaml")
    picture = np.asarray(render_grid(grid, style="trinary").convert("L"))
    np.testing.assert_array_equal(picture, read_pgm_by_hand(image_path))
    # Observed columns 25..39 plus a 10-cell margin on the left: columns 15..39 remain.
    assert render_grid(grid, crop=True).size == (25, 10)
    big = render_grid(grid, scale=3, trajectory=np.array([[-1.2, 5.7], [-0.4, 6.0]]))
    assert big.size == (120, 30)
    assert tuple(np.asarray(big)[29, 1]) == (214, 39, 40)  # the path starts at the bottom left


def test_empty_map_cannot_be_saved_but_renders_as_one_grey_pixel(tmp_path):
    grid = OccupancyGrid(0.05)
    with pytest.raises(ValueError, match="empty map"):
        save_ros_map(grid, tmp_path / "empty.yaml")
    assert not (tmp_path / "empty.pgm").exists()
    assert render_grid(grid).size == (1, 1)


def test_sixteen_bit_pgm_is_scaled_by_its_full_range(tmp_path):
    pixels = np.array([[0, 22937, 22938, 52429, 52430, 65535]], dtype=">u2")
    # occ = 1 - v / 65535: 1.0, 0.650004, 0.649989, 0.199992, 0.199977, 0.0
    (tmp_path / "map.pgm").write_bytes(b"P5\n6 1\n65535\n" + pixels.tobytes())
    (tmp_path / "map.yaml").write_text(
        "image: map.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.19998\n"
    )
    data, _ = load_ros_map_data(tmp_path / "map.yaml")
    np.testing.assert_array_equal(data, [[100, 100, -1, -1, 0, 0]])


def nav2_reference(image: Image.Image, metadata: MapMetadata) -> np.ndarray:
    """nav2 ``loadMapFromFile`` in plain float64, pixel by pixel arrays (the slow, obvious way)."""
    if image.mode in ("I;16", "I"):
        colour, alpha, full = np.asarray(image, dtype=np.float64)[:, :, None], None, 65535.0
    else:
        values = np.asarray(image, dtype=np.float64)
        values = values[:, :, None] if values.ndim == 2 else values
        has_alpha = image.mode in ("LA", "RGBA")
        colour = values[:, :, :-1] if has_alpha else values
        alpha, full = (values[:, :, -1] if has_alpha else None), 255.0
    total = colour.sum(axis=2) * (3.0 / colour.shape[2])
    count = 3.0
    if metadata.mode == "trinary" and alpha is not None:
        total, count = total + alpha, 4.0
    shade = total / count / full
    occ = shade if metadata.negate else 1.0 - shade
    out = np.full(shade.shape, -1, dtype=np.int64)
    for (row, col), value in np.ndenumerate(occ):
        if metadata.mode == "raw":
            percent = math.floor(shade[row, col] * 255.0 + 0.5)
            out[row, col] = percent if 0 <= percent <= 100 else -1
        elif metadata.occupied_thresh < value:
            out[row, col] = 100
        elif value < metadata.free_thresh:
            out[row, col] = 0
        elif metadata.mode == "scale":
            span = metadata.occupied_thresh - metadata.free_thresh
            out[row, col] = round((value - metadata.free_thresh) / span * 100.0)
        if metadata.mode == "scale" and alpha is not None and alpha[row, col] != full:
            out[row, col] = -1
    return out[::-1].astype(np.int8)


@pytest.mark.parametrize("pil_mode", ["L", "LA", "RGB", "RGBA", "I;16"])
@pytest.mark.parametrize("map_mode", ["trinary", "scale", "raw"])
@pytest.mark.parametrize("negate", [False, True])
def test_integer_table_conversion_matches_the_float_reference(pil_mode, map_mode, negate):
    rng = np.random.default_rng(7)
    if pil_mode == "I;16":
        image = Image.fromarray(rng.integers(0, 65536, (13, 17), dtype=np.uint16))
    else:
        bands = len(pil_mode)
        pixels = rng.integers(0, 256, (13, 17, bands), dtype=np.uint8)
        pixels[0, :, -1] = 255  # some opaque pixels in the alpha modes
        image = Image.fromarray(pixels[:, :, 0] if bands == 1 else pixels)
    assert image.mode == pil_mode
    metadata = MapMetadata(Path("x.png"), 0.05, (0.0, 0.0, 0.0), negate, 0.65, 0.196, map_mode)
    result = image_to_occupancy(image, metadata)
    assert result.dtype == np.int8 and result.flags.c_contiguous
    np.testing.assert_array_equal(result, nav2_reference(image, metadata))
