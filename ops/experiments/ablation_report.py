"""Tables and plots of the ablation study from its results file (``ablation.py --report``).

Writes markdown tables to stdout, ``docs/img/ablation/error_vs_particles_<world>.png`` (error
against particle count, one line per method) and ``docs/img/ablation/gallery_corridor.png`` (the
corridor maps of every method at 30 particles), drawn with Pillow only.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

IMG_DIR = Path("docs/img/ablation")
CONSISTENT_RELATIONS_M = 0.1
"""A real-log run whose mean relations error is above this has a broken map (a doubled corridor
or a missed loop closure: the good runs score 0.02 to 0.045 m)."""
PALETTE = [
    (31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]  # fmt: skip


def _load(path: Path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    latest: dict[tuple, dict] = {}
    for row in rows:
        latest[(row["world"], row["method"], row["particles"], row["seed"])] = row
    return list(latest.values())


def _stat(values: list[float], digits: int = 3) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}"


def _tables(rows: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        groups[(row["world"], row["particles"], row["method"])].append(row)
    sim = [k for k in groups if "ate_rmse_m" in groups[k][0]]
    real = [k for k in groups if "relations_trans_mean_m" in groups[k][0]]
    lines = [
        "| world | N | method | seeds | ATE RMSE [m] | median [m] | ATE max [m] | map mean [m] "
        "| coverage | consistent | CPU [s] | resamples | degree | detector [ms] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key in sorted(sim):
        g = groups[key]
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {len(g)} | {_stat([r['ate_rmse_m'] for r in g])} "
            f"| {np.median([r['ate_rmse_m'] for r in g]):.3f} "
            f"| {_stat([r['ate_max_m'] for r in g], 2)} | {_stat([r['map_mean_m'] for r in g])} "
            f"| {_stat([r['map_coverage'] for r in g], 2)} "
            f"| {sum(r['consistent'] for r in g)}/{len(g)} "
            f"| {_stat([r.get('cpu_s') for r in g], 1)} "
            f"| {_stat([r['resamples'] for r in g], 0)} "
            f"| {_stat([r['degree_mean'] for r in g], 2)} "
            f"| {_stat([r['detector_ms_median'] for r in g], 4)} |"
        )
    if real:
        lines += [
            "",
            "| log | N | method | seeds | relations trans. [m] | median [m] | relations rot. [deg] "
            f"| matched | consistent (<= {CONSISTENT_RELATIONS_M} m) | CPU [s] | resamples |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for key in sorted(real):
            g = groups[key]
            good = sum(r["relations_trans_mean_m"] <= CONSISTENT_RELATIONS_M for r in g)
            lines.append(
                f"| {key[0]} | {key[1]} | {key[2]} | {len(g)} "
                f"| {_stat([r['relations_trans_mean_m'] for r in g])} "
                f"| {np.median([r['relations_trans_mean_m'] for r in g]):.3f} "
                f"| {_stat([r['relations_rot_mean_deg'] for r in g], 2)} "
                f"| {g[0]['relations_matched']} "
                f"| {good}/{len(g)} "
                f"| {_stat([r.get('cpu_s') for r in g], 1)} "
                f"| {_stat([r['resamples'] for r in g], 0)} |"
            )
    return "\n".join(lines)


def _line_plot(series: dict[str, list[tuple[float, float]]], title: str, path: Path) -> None:
    """Error (y) against particle count (x, log scale) for each method, with a legend."""
    width, height, margin = 720, 420, 60
    image = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(image)
    xs = sorted({x for points in series.values() for x, _ in points})
    ys = [y for points in series.values() for _, y in points]
    if not xs or not ys:
        return
    x_lo, x_hi = np.log(min(xs)) - 0.2, np.log(max(xs)) + 0.2
    y_hi = max(ys) * 1.1 or 1.0

    def to_px(x: float, y: float) -> tuple[float, float]:
        px = margin + (np.log(x) - x_lo) / (x_hi - x_lo) * (width - 2 * margin - 150)
        return px, height - margin - y / y_hi * (height - 2 * margin)

    draw.rectangle([margin, margin, width - margin - 150, height - margin], outline="black")
    for x in xs:
        px, _ = to_px(x, 0)
        draw.text((px - 8, height - margin + 6), str(int(x)), fill="black")
    for tick in np.linspace(0, y_hi, 5):
        _, py = to_px(xs[0], tick)
        draw.text((8, py - 6), f"{tick:.2f}", fill="black")
    draw.text((margin, 20), title, fill="black")
    draw.text((width // 2 - 80, height - 24), "particles (log scale)", fill="black")
    for index, (name, points) in enumerate(sorted(series.items())):
        colour = PALETTE[index % len(PALETTE)]
        pixels = [to_px(x, y) for x, y in sorted(points)]
        if len(pixels) > 1:
            draw.line(pixels, fill=colour, width=2)
        for px, py in pixels:
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=colour)
        ly = margin + 16 * index
        draw.line(
            [width - margin - 140, ly + 6, width - margin - 120, ly + 6], fill=colour, width=3
        )
        draw.text((width - margin - 115, ly), name, fill="black")
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)


def _plots(rows: list[dict]) -> list[Path]:
    written = []
    by_world: dict[str, dict[str, dict[int, list[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for row in rows:
        error = row.get("ate_rmse_m", row.get("relations_trans_mean_m"))
        by_world[row["world"]][row["method"]][row["particles"]].append(error)
    for world, methods in by_world.items():
        # only the methods run at several particle counts: one line each, distinct colours
        series = {
            method: [(n, float(np.mean(v))) for n, v in counts.items()]
            for method, counts in methods.items()
            if len(counts) > 1
        }
        metric = "relations error [m]" if world in ("intel", "fr079") else "ATE RMSE [m]"
        path = IMG_DIR / f"error_vs_particles_{world}.png"
        _line_plot(series, f"{world}: {metric} against particle count", path)
        written.append(path)
    return written


def _gallery(maps_dir: Path, world: str = "corridor", particles: int = 30) -> Path | None:
    tiles = sorted(maps_dir.glob(f"{world}_*_{particles}_0.png"))
    if not tiles:
        return None
    images = [Image.open(t).convert("RGB") for t in tiles]
    cell_w = 520
    scaled = [im.resize((cell_w, max(1, int(im.height * cell_w / im.width)))) for im in images]
    cell_h = max(im.height for im in scaled) + 24
    columns = 2
    rows = (len(scaled) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * cell_w, rows * cell_h), "white")
    draw = ImageDraw.Draw(sheet)
    for index, (tile, image) in enumerate(zip(tiles, scaled, strict=True)):
        x, y = (index % columns) * cell_w, (index // columns) * cell_h
        sheet.paste(image, (x, y + 20))
        method = tile.stem[len(world) + 1 : -len(f"_{particles}_0")]
        draw.text((x + 6, y + 4), method, fill="black")
    path = IMG_DIR / f"gallery_{world}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path


def write_report(results: Path) -> None:
    rows = _load(results)
    print(_tables(rows))
    for path in _plots(rows):
        print(f"wrote {path}")
    gallery = _gallery(results.parent / "maps")
    if gallery is not None:
        print(f"wrote {gallery}")
