"""The dashboard in a real browser (Debian's headless Chromium driven by Playwright) against the
real server: a uvicorn thread running ``server.app.create_app`` with its own data folder, and the
server's demo robot driving the simulated hospital through the public ingest WebSocket.

Screenshots of the main views are written to ``artifacts/``.
"""

from __future__ import annotations

import io
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import httpx
import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
VIEWPORT = {"width": 1440, "height": 900}
WALL_TOLERANCE_M = 0.3
MARKER_RGB = (11, 95, 118)  # COLORS.pose in mapview.js
# Chromium reports failed requests (4xx) on the console; the error-message test expects one.
EXPECTED_CONSOLE = ("Failed to load resource",)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    import uvicorn

    from server.app import create_app
    from server.features.demo import DemoRobot
    from server.settings import Settings
    from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

    data = tmp_path_factory.mktemp("dashboard-data")
    logs = data / "logs"
    replay_sim = Simulator(make_world("hospital", seed=0), lidar=LIDAR_PRESETS["tim781"], seed=7)
    replay_files = replay_sim.write(logs, duration_s=5.0, name="ward-short")
    settings = Settings(
        host="127.0.0.1",
        port=free_port(),
        data_dir=data,
        logs_dir=logs,
        viser_enabled=True,
        viser_port=free_port(),
        default_particles=8,
    )
    ready = threading.Event()
    app = create_app(settings, on_ready=lambda _app: ready.set())
    config = uvicorn.Config(
        app, host="127.0.0.1", port=settings.port, log_level="warning", lifespan="on"
    )
    uvicorn_server = uvicorn.Server(config)
    thread = threading.Thread(target=uvicorn_server.run, name="uvicorn", daemon=True)
    thread.start()
    assert ready.wait(180), "server did not become ready"
    url = f"http://127.0.0.1:{settings.port}"
    robot = DemoRobot(url)
    robot.start()
    yield SimpleNamespace(url=url, app=app, robot=robot, replay_files=replay_files)
    robot.stop()
    uvicorn_server.should_exit = True
    thread.join(20)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        instance = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        yield instance
        instance.close()


@pytest.fixture(scope="module")
def page(browser, server):
    ARTIFACTS.mkdir(exist_ok=True)
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    tab = context.new_page()
    tab.console_errors = []
    tab.on(
        "console",
        lambda message: (
            tab.console_errors.append(message.text) if message.type == "error" else None
        ),
    )
    tab.on("pageerror", lambda error: tab.console_errors.append(f"uncaught: {error}"))
    tab.goto(server.url)
    yield tab
    context.close()


def unexpected_errors(tab) -> list[str]:
    return [text for text in tab.console_errors if not text.startswith(EXPECTED_CONSOLE)]


def wait_for_poses(tab, count: int, timeout_ms: int = 90_000) -> None:
    tab.wait_for_function(
        f"window.wardslam?.live.view.meta && window.wardslam.live.view.stats.poses >= {count}",
        timeout=timeout_ms,
    )


SAMPLE_CANVAS_JS = """() => {
  const view = window.wardslam.live.view;
  const canvas = view.base;
  const pixels = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
  const walls = [];
  let free = 0;
  let checksum = 0;
  for (let y = 0; y < canvas.height; y += 2) {
    for (let x = 0; x < canvas.width; x += 2) {
      const i = (y * canvas.width + x) * 4;
      const [r, g, b] = [pixels[i], pixels[i + 1], pixels[i + 2]];
      checksum = (checksum * 31 + r + 7 * g + 13 * b) % 1000000007;
      if (r < 90 && g < 100 && b < 110) walls.push(view.screenToWorld(x / view.dpr, y / view.dpr));
      else if (r > 250 && g > 250 && b > 250) free += 1;
    }
  }
  return { walls, free, checksum };
}"""


ZOOM_TO_ROBOT_JS = """() => {
  const view = window.wardslam.live.view;
  view.autoFit = false;
  view.scale = 60;
  view.center = [view.pose.x, view.pose.y];
  view.viewChanged();
}"""


def dilate(mask: np.ndarray, cells: int) -> np.ndarray:
    """Binary dilation by a (2 cells + 1) square, by repeated 3 x 3 steps."""
    out = mask.copy()
    for _ in range(cells):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


def test_page_loads_without_console_errors(page):
    page.wait_for_function("window.wardslam?.started === true", timeout=30_000)
    page.wait_for_selector(".session", timeout=60_000)
    assert page.title().startswith("WardSLAM")
    assert page.locator("#version").inner_text().startswith("v")
    assert unexpected_errors(page) == []


def test_simulated_robot_map_appears_with_walls_where_the_world_has_them(page):
    from slamcore.sim import make_world

    wait_for_poses(page, 5)
    page.click("label.toggle:has(#layer-grid)")  # grid lines off: sample the map pixels only
    page.wait_for_timeout(300)
    first = page.evaluate(SAMPLE_CANVAS_JS)
    page.wait_for_function(
        "window.wardslam.live.view.meta.version >= 3"
        " && window.wardslam.live.view.stats.poses >= 40",
        timeout=60_000,
    )
    page.wait_for_timeout(1000)
    later = page.evaluate(SAMPLE_CANVAS_JS)
    assert later["checksum"] != first["checksum"], "the map canvas did not change"
    assert later["free"] > 500, "no free space drawn"
    # Zoom in around the robot (3 px per 5 cm cell) so that walls are whole pixels, then sample.
    page.evaluate(ZOOM_TO_ROBOT_JS)
    page.wait_for_timeout(500)
    later = page.evaluate(SAMPLE_CANVAS_JS)
    page.click("label.toggle:has(#layer-grid)")
    page.click("#fit-map")
    walls = np.asarray(later["walls"], dtype=np.float64)
    assert walls.shape[0] >= 100, f"only {walls.shape[0]} wall pixels drawn"

    world = make_world("hospital", seed=0)
    near_wall = dilate(world.occupied, int(round(WALL_TOLERANCE_M / world.resolution)))
    cols, rows = world.world_to_cell(walls)
    inside = (rows >= 0) & (rows < near_wall.shape[0]) & (cols >= 0) & (cols < near_wall.shape[1])
    hits = np.zeros(walls.shape[0], dtype=bool)
    hits[inside] = near_wall[rows[inside], cols[inside]]
    assert hits.mean() >= 0.9, f"only {hits.mean():.0%} of drawn walls lie on the world's walls"
    assert unexpected_errors(page) == []


MARKER_JS = """() => {
  const view = window.wardslam.live.view;
  const [sx, sy] = view.stats.markerScreen;
  const ctx = view.overlay.getContext("2d");
  const d = view.dpr;
  const p = ctx.getImageData(Math.round(sx * d), Math.round(sy * d), 1, 1).data;
  return { screen: [sx, sy], pose: [view.pose.x, view.pose.y], rgb: [p[0], p[1], p[2]] };
}"""


def test_pose_marker_moves(page, server):
    wait_for_poses(page, 10)
    before = page.evaluate(MARKER_JS)
    page.wait_for_timeout(2500)
    after = page.evaluate(MARKER_JS)
    moved_m = float(np.hypot(*(np.subtract(after["pose"], before["pose"]))))
    moved_px = float(np.hypot(*(np.subtract(after["screen"], before["screen"]))))
    assert moved_m > 0.2, f"the robot pose moved only {moved_m:.2f} m in 2.5 s"
    assert moved_px > 1.0, "the marker did not move on screen"
    # The marker's centre pixel carries the marker colour.
    assert np.abs(np.subtract(after["rgb"], MARKER_RGB)).max() <= 40, after["rgb"]
    page.screenshot(path=ARTIFACTS / "dashboard.png")
    assert unexpected_errors(page) == []


def test_stream_reconnects_by_itself_after_the_socket_drops(page):
    wait_for_poses(page, 10)
    page.evaluate("window.wardslam.live.stream.socket.close()")
    page.wait_for_function(
        "document.querySelector('#stream-state').textContent.startsWith('Reconnecting')",
        timeout=5_000,
    )
    poses = page.evaluate("window.wardslam.live.view.stats.poses")
    page.wait_for_function(
        f"document.querySelector('#stream-state').textContent === 'Live' "
        f"&& window.wardslam.live.view.stats.poses > {poses + 5}",
        timeout=20_000,
    )
    assert unexpected_errors(page) == []


def test_saved_map_appears_in_the_gallery_and_its_pgm_downloads(page):
    page.click(".tab[data-view=live]")
    page.fill("#save-map-name", "ward-3-east")
    page.click("#save-map-button")
    page.wait_for_selector(".toast.ok >> text=Map saved", timeout=20_000)
    page.click(".tab[data-view=maps]")
    card = page.locator('.map-card[data-map-name="ward-3-east"]')
    card.wait_for(timeout=10_000)
    page.wait_for_function(
        """() => { const img = document.querySelector('.map-card[data-map-name="ward-3-east"] img');
                   return img && img.complete && img.naturalWidth > 0; }""",
        timeout=10_000,
    )
    with page.expect_download(timeout=10_000) as download_info:
        card.locator("button[data-file=pgm]").click()
    download = download_info.value
    assert download.suggested_filename == "ward-3-east.pgm"
    data = Path(download.path()).read_bytes()
    assert data.startswith(b"P5"), data[:16]
    from PIL import Image

    image = Image.open(io.BytesIO(data))
    assert image.size[0] > 10 and image.size[1] > 10
    page.screenshot(path=ARTIFACTS / "maps.png")
    assert unexpected_errors(page) == []


def test_imported_ros_map_appears_in_the_gallery_and_can_be_deleted(page, server):
    page.click(".tab[data-view=maps]")
    page.click("#import-toggle")
    page.set_input_files("#import-yaml", str(server.replay_files["map"]))
    page.set_input_files("#import-image", str(server.replay_files["map_image"]))
    page.fill("#import-name", "hospital-truth")
    page.click("#import-form button[type=submit]")
    card = page.locator('.map-card[data-map-name="hospital-truth"]')
    card.wait_for(timeout=15_000)
    assert "import" in card.inner_text().lower()
    page.once("dialog", lambda dialog: dialog.accept())
    card.locator("[data-action=delete]").click()
    card.wait_for(state="detached", timeout=10_000)
    assert page.locator('.map-card[data-map-name="ward-3-east"]').count() == 1
    assert unexpected_errors(page) == []


def test_replay_job_started_from_the_page_reaches_100_percent(page, server):
    page.click(".tab[data-view=replay]")
    page.wait_for_selector("#replay-log option[value='ward-short.clf']", state="attached")
    page.select_option("#replay-log", "ward-short.clf")
    page.fill("#replay-truth", "ward-short.tum")
    page.fill("#replay-particles", "5")
    page.click("#replay-start")
    page.wait_for_selector("#job-card[data-status=done]", timeout=90_000)
    assert page.locator("#job-percent").inner_text() == "100 %"
    assert page.locator("#job-progress").evaluate("el => el.style.width") == "100%"
    page.wait_for_selector("#metrics-card:not(.hidden)")
    rows = page.locator("#metrics-table tbody tr")
    assert rows.count() >= 2
    assert "ate" in page.locator("#metrics-table").inner_text().lower()
    page.screenshot(path=ARTIFACTS / "replay.png")
    assert unexpected_errors(page) == []


def test_replay_can_be_cancelled_and_an_uploaded_log_replays(page, server):
    page.click(".tab[data-view=replay]")
    page.select_option("#replay-log", "ward-short.clf")
    page.fill("#replay-truth", "")
    page.select_option("#replay-speed", "realtime")
    page.click("#replay-start")
    page.wait_for_selector("#job-card[data-status=running]", timeout=30_000)
    page.click("#job-cancel")
    page.wait_for_selector("#job-card[data-status=cancelled]", timeout=30_000)

    page.set_input_files("#replay-upload", str(server.replay_files["log"]))
    page.select_option("#replay-speed", "max")
    page.fill("#replay-max-scans", "20")
    page.click("#replay-start")
    page.wait_for_function(
        "document.querySelector('#job-title').textContent.includes('upload:')", timeout=15_000
    )
    page.wait_for_selector("#job-card[data-status=done]", timeout=60_000)
    assert "20 / 20 scans" in page.locator("#job-status").inner_text()
    page.fill("#replay-max-scans", "")
    assert unexpected_errors(page) == []


def viser_scene(url: str, seconds: float = 3.0) -> list[dict]:
    """Messages a viser client receives on connect (viser 1.1.1 wire format, see
    viser/infra/_infra.py: sizes, zstd msgpack, aligned binary buffers)."""
    import msgspec
    import zstandard
    from websockets.sync.client import connect

    messages = []
    with connect(url.replace("http://", "ws://"), subprotocols=["viser-v1.1.1"],
                 open_timeout=10, max_size=None) as ws:  # fmt: skip
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                break
            size = int.from_bytes(frame[:8], "little")
            compressed = int.from_bytes(frame[8:16], "little")
            inner = zstandard.ZstdDecompressor().decompress(
                frame[16 : 16 + compressed], max_output_size=size
            )
            batch = msgspec.msgpack.decode(inner)["messages"]
            messages.extend(batch)
            if any(m.get("type") == "ReplayDoneMessage" for m in batch):
                break  # the scene backlog for a new client is complete
    return messages


def test_viser_page_answers_and_its_scene_has_the_map(page, server):
    from PIL import Image

    viser_url = httpx.get(f"{server.url}/api/v1/config", timeout=10).json()["viser_url"]
    assert viser_url, "the 3-D view is not running"
    response = httpx.get(viser_url, timeout=10)
    assert response.status_code == 200 and "<html" in response.text.lower()

    messages = viser_scene(viser_url)
    images = [m for m in messages if m.get("type") == "ImageMessage" and m.get("name") == "/map"]
    assert images, "the viser scene has no /map image"
    props = images[-1]["props"]
    texture = np.asarray(Image.open(io.BytesIO(props["_data"])).convert("RGB"))
    dark = (texture.max(axis=2) < 90).sum()
    white = (texture.min(axis=2) > 250).sum()
    assert dark > 50 and white > 500, (dark, white)
    assert props["render_width"] > 5 and props["render_height"] > 5
    names = {m.get("name") for m in messages}
    assert {"/trajectory", "/robot"} <= names

    page.click(".tab[data-view=viewer3d]")
    frame = page.frame_locator("#viser-frame")
    frame.locator("canvas").first.wait_for(timeout=30_000)
    page.wait_for_timeout(2500)
    page.screenshot(path=ARTIFACTS / "viewer3d.png")
    page.click(".tab[data-view=live]")


DEGRADED_POSES_JS = """() => {
  const live = window.wardslam.live;
  const pose = live.view.pose;
  for (let i = 0; i < 6; i++) {
    live.stream.dispatch(JSON.stringify({ type: "pose", timestamp: i, x: pose.x + 0.1 * i,
      y: pose.y, theta: pose.theta, covariance: [0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001],
      n_effective: 5, match_score: 0.5, elapsed_s: 0.01, sensor_weights: {},
      degradation: { degree: 0.8, corridor: true } }));
  }
  return live.view.degradedSpans.filter((span) => span[2]).length;
}"""


def test_degradation_degree_from_the_stream_shows_a_plot_and_amber_trail(page):
    page.click(".tab[data-view=live]")
    degraded = page.evaluate(DEGRADED_POSES_JS)
    assert degraded == 6
    page.wait_for_selector("#card-degradation:not(.hidden)", timeout=2_000)
    assert page.locator("#val-degradation").inner_text() == "0.80 · corridor"


LOOP_RGB = (217, 70, 239)  # OVERLAY_COLORS.loop in overlay.js

# Every scene the stream hands the page gets two loop-closure edges beside the robot, and one pose
# message carries the loop-closure counters: the page's own stream path (dispatch -> handlers).
INJECT_LOOPS_JS = """() => {
  const live = window.wardslam.live;
  const { x, y } = live.view.pose;
  const loops = [[x - 1.5, y - 1.0, x + 1.5, y + 1.0], [x - 1.5, y + 1.0, x + 1.5, y - 1.0]];
  const original = live.stream.handlers.onScene;
  live.stream.handlers.onScene = (scene) => original({ ...scene, loops });
  window.restoreScenes = () => { live.stream.handlers.onScene = original; };
  const scene = live.view.scene || { particles: [], weights: [], trajectory: [], scan: [] };
  live.stream.dispatch(JSON.stringify({ ...scene, type: "scene" }));
  live.stream.dispatch(JSON.stringify({ type: "pose", timestamp: 1, x, y, theta: 0,
    covariance: [0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001], n_effective: 5, match_score: 0.5,
    elapsed_s: 0.01, sensor_weights: {},
    loop_closure: { closures: 2, corrections: 1, optimizations: 1, nodes: 40 } }));
  return loops;
}"""

LOOP_PIXELS_JS = """([r, g, b]) => {
  const canvas = window.wardslam.live.view.overlay;
  const pixels = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
  let count = 0;
  for (let i = 0; i < pixels.length; i += 4) {
    const [dr, dg, db] = [pixels[i] - r, pixels[i + 1] - g, pixels[i + 2] - b];
    if (pixels[i + 3] > 200 && Math.abs(dr) + Math.abs(dg) + Math.abs(db) < 60) count += 1;
  }
  return count;
}"""


def test_loop_closure_edges_draw_on_the_live_map_and_the_toggle_hides_them(page):
    page.click(".tab[data-view=live]")
    wait_for_poses(page, 1)
    page.evaluate("window.wardslam.live.view.follow = false")
    page.evaluate(ZOOM_TO_ROBOT_JS)
    try:
        page.evaluate(INJECT_LOOPS_JS)
        page.wait_for_function("window.wardslam.live.view.stats.loopsDrawn === 2", timeout=5_000)
        assert page.evaluate(LOOP_PIXELS_JS, list(LOOP_RGB)) > 100
        page.wait_for_selector("#stat-loops:not(.hidden)", timeout=2_000)
        assert page.locator("#loop-closures").inner_text() == "2"
        assert page.locator("#loop-corrections").inner_text() == "1"
        page.screenshot(path=str(ARTIFACTS / "dashboard-loops.png"))

        page.click("label:has(#layer-loops)")
        page.wait_for_function("window.wardslam.live.view.stats.loopsDrawn === 0", timeout=5_000)
        page.wait_for_timeout(300)  # a scene or two more, still carrying the edges
        assert page.evaluate("window.wardslam.live.view.scene.loops.length") == 2
        assert page.evaluate(LOOP_PIXELS_JS, list(LOOP_RGB)) == 0
        page.click("label:has(#layer-loops)")
        page.wait_for_function("window.wardslam.live.view.stats.loopsDrawn === 2", timeout=5_000)
    finally:
        page.evaluate("window.restoreScenes && window.restoreScenes()")
    assert unexpected_errors(page) == []


def test_api_errors_appear_as_readable_messages(page):
    page.click(".tab[data-view=replay]")
    page.select_option("#replay-log", "ward-short.clf")
    page.fill("#replay-truth", "no-such-truth.tum")
    page.click("#replay-start")
    toast = page.locator(".toast.error", has_text="no-such-truth.tum")
    toast.wait_for(timeout=10_000)
    assert "Could not start the replay" in toast.inner_text()
    assert unexpected_errors(page) == []


@pytest.fixture(scope="module")
def locked_server(tmp_path_factory):
    """A second server that requires tokens (no robot, no 3-D view, no JIT warm-up)."""
    import uvicorn

    from server.app import create_app
    from server.settings import Settings

    settings = Settings(
        host="127.0.0.1",
        port=free_port(),
        data_dir=tmp_path_factory.mktemp("locked-data"),
        operator_tokens=["op-secret"],
        viser_enabled=False,
        warmup=False,
    )
    ready = threading.Event()
    app = create_app(settings, on_ready=lambda _app: ready.set())
    config = uvicorn.Config(
        app, host="127.0.0.1", port=settings.port, log_level="warning", lifespan="on"
    )
    uvicorn_server = uvicorn.Server(config)
    thread = threading.Thread(target=uvicorn_server.run, name="uvicorn-locked", daemon=True)
    thread.start()
    assert ready.wait(60)
    url = f"http://127.0.0.1:{settings.port}"
    created = httpx.post(
        f"{url}/api/v1/sessions",
        json={"robot_id": "night-shift"},
        headers={"Authorization": "Bearer op-secret"},
        timeout=30,
    )
    assert created.status_code == 201, created.text
    yield url
    uvicorn_server.should_exit = True
    thread.join(20)


def test_page_asks_for_a_token_keeps_it_and_streams_with_it(browser, locked_server):
    context = browser.new_context(viewport=VIEWPORT)
    tab = context.new_page()
    errors = []
    tab.on("pageerror", lambda error: errors.append(str(error)))
    tab.goto(locked_server)
    tab.wait_for_selector("#token-modal:not(.hidden)", timeout=15_000)
    tab.fill("#token-input", "wrong-token")
    tab.click("#token-form button[type=submit]")
    tab.wait_for_selector("#token-modal:not(.hidden)", timeout=15_000)  # refused: asked again
    tab.fill("#token-input", "op-secret")
    tab.click("#token-form button[type=submit]")
    tab.wait_for_selector(".session >> text=night-shift", timeout=15_000)
    tab.wait_for_function(
        "document.querySelector('#stream-state').textContent === 'Live'", timeout=15_000
    )
    assert tab.evaluate("sessionStorage.getItem('wardslam.token')") == "op-secret"
    tab.reload()
    tab.wait_for_selector(".session >> text=night-shift", timeout=15_000)
    assert tab.locator("#token-modal").is_hidden()
    assert errors == []
    context.close()


DECODE_AND_PAINT_JS = """async ([data, width, height]) => {
  const { inflateCells } = await import("/assets/stream.js");
  const { paintCells, knownBounds } = await import("/assets/gridimage.js");
  const cells = await inflateCells(data);
  const pixels = new Uint8ClampedArray(width * height * 4);
  paintCells(cells, width, height, new Uint32Array(pixels.buffer));
  const known = knownBounds(cells, width, height);
  return { cells: Array.from(cells), rgba: Array.from(pixels), known };
}"""


def slow_paint(cells: np.ndarray) -> np.ndarray:
    """Reference for paintCells: RGBA rows top = highest y; 0..100 ramps free -> occupied."""
    free, occupied, unknown = np.array([255, 255, 255]), np.array([31, 44, 58]), [230, 234, 239]
    height, width = cells.shape
    out = np.zeros((height, width, 4), dtype=np.uint8)
    for row in range(height):
        for col in range(width):
            value = int(cells[row, col])
            rgb = (
                unknown
                if not 0 <= value <= 100
                else np.rint(free + (occupied - free) * value / 100)
            )
            out[height - 1 - row, col, :3] = rgb
            out[height - 1 - row, col, 3] = 255
    return out


def test_tile_decoding_and_painting_match_a_numpy_reference(page):
    from server.sessions.tiles import encode_cells

    rng = np.random.default_rng(11)
    cells = rng.integers(-1, 101, size=(23, 37)).astype(np.int8)
    cells[:5] = -1  # unknown margin at the bottom
    cells[[7, 9], 3] = -128  # out-of-range values draw as unknown
    result = page.evaluate(DECODE_AND_PAINT_JS, [encode_cells(cells), 37, 23])
    np.testing.assert_array_equal(np.asarray(result["cells"], dtype=np.int8).reshape(23, 37), cells)
    rgba = np.asarray(result["rgba"], dtype=np.int64).reshape(23, 37, 4)
    assert np.abs(rgba - slow_paint(cells)).max() <= 1
    known = cells >= 0
    rows, cols = np.nonzero(known)
    assert result["known"] == [cols.min(), rows.min(), cols.max(), rows.max()]
