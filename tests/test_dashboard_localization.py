"""Localization in the live view, in headless Chromium against a real server (issue 14): the
localization score plot and its alarm, "Continue in localization" on a mapping session, and the
initial pose by click-and-drag ("2D Pose Estimate"). A screenshot goes to ``artifacts/``."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from tests.delivery_fixtures import import_hospital
from tests.server_fixtures import running_server
from tests.test_dashboard import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, VIEWPORT, unexpected_errors

pytestmark = pytest.mark.browser

EVERY_SCAN = {"update_min_d": 0.0, "update_min_a": 0.0}
"""Filter update on every scan, so that a new initial pose shows in the next pose."""
NO_RECOVERY = {"recovery_alpha_fast": 0.0, "relocalize_after": 0}
"""A wrong pose stays wrong until someone sets the initial pose."""


class Robot:
    """The simulated hospital robot feeding one session over HTTP, a scan at a time."""

    def __init__(self, client, session_id: str, seed: int):
        self.client = client
        self.base = f"/api/v1/sessions/{session_id}"
        self.events = Simulator(
            make_world("hospital", seed=0), lidar=LIDAR_PRESETS["tim781"], seed=seed
        )
        self.events = self.events.stream()
        self.truth = None

    def drive(self, scans: int) -> dict:
        """Send the next ``scans`` scans with their odometry; the last answer's pose."""
        odometry, pose = [], None
        while scans:
            event = next(self.events)
            if event.kind == "odom":
                o = event.message
                odometry.append({"timestamp": o.timestamp, "x": o.x, "y": o.y, "theta": o.theta})
            elif event.kind == "scan":
                assert self.client.post(f"{self.base}/odometry", json=odometry).status_code == 200
                ranges = [r if math.isfinite(r) else None for r in event.message.ranges.tolist()]
                scan = {"timestamp": event.message.timestamp, "ranges": ranges}
                response = self.client.post(f"{self.base}/scans?wait=true", json=scan)
                assert response.status_code == 200, response.text
                odometry, pose, scans = [], response.json()["poses"][-1], scans - 1
                self.truth = event.true_pose
        return pose


def _laser() -> dict:
    return Simulator(
        make_world("hospital", seed=0), lidar=LIDAR_PRESETS["tim781"]
    ).laser_spec.to_dict()


def _localization_session(client, map_id: str, robot_id: str, **config) -> str:
    x, y, theta = make_world("hospital", seed=0).start_pose()
    body = {"robot_id": robot_id, "mode": "localization", "map_id": map_id, "laser": _laser(),
            "initial_pose": {"x": x, "y": y, "theta": theta},
            "config": {"localization": {"particles": 200, **EVERY_SCAN, **config}}}  # fmt: skip
    response = client.post("/api/v1/sessions", json=body)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _wait(predicate, timeout: float = 30.0, what=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"condition never held: {what() if what else ''}")


def _watch(page, session_id: str) -> None:
    """Click the session in the Robots list and wait for its stream's map."""
    page.locator(f"li.session[data-session-id='{session_id}']").click(timeout=30_000)
    page.wait_for_function(
        f"window.wardslam.live.sessionId === '{session_id}' && window.wardslam.live.view.meta",
        timeout=30_000,
    )


def _heading_error(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed")
    from playwright.sync_api import sync_playwright

    tmp = tmp_path_factory.mktemp("dash-loc")
    with running_server(tmp / "data") as server, server.client() as client:
        map_id = import_hospital(client, tmp)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            page = browser.new_page(viewport=VIEWPORT)
            page.console_errors = []
            page.on("pageerror", lambda error: page.console_errors.append(f"uncaught: {error}"))
            page.goto(server.url)
            yield page, client, map_id
            browser.close()


def test_score_plot_shows_for_a_localization_session_and_turns_red_on_the_alarm(setup):
    page, client, map_id = setup
    normal = _localization_session(client, map_id, "loc-normal")
    # An alarm at any score below 1.0 after 0 s always rings: the session gets the warning.
    tight = _localization_session(client, map_id, "loc-tight", score_alarm=1.0, score_alarm_s=0)
    _wait(lambda: page.locator(f"li.session[data-session-id='{tight}']").count())
    _watch(page, normal)
    robot = Robot(client, normal, seed=3)
    pose = robot.drive(6)
    assert pose["localizationScore"] > 0.5
    page.locator("#card-locscore").wait_for(state="visible", timeout=30_000)
    # The stream sends the latest pose at its own rate: drive until the plot has a few.
    samples = "window.wardslam.live.localization.plot.samples.get('score').length"
    _wait(lambda: robot.drive(1) and page.evaluate(samples) >= 3)
    assert "alarm" not in page.locator("#val-locscore").get_attribute("class")
    assert page.locator("#localize-button").is_hidden()
    assert page.locator("#pose-estimate").is_visible()

    _watch(page, tight)
    tight_robot = Robot(client, tight, seed=3)
    warnings = f"/api/v1/sessions/{tight}"
    _wait(
        lambda: tight_robot.drive(1) and "localization" in client.get(warnings).json()["warnings"]
    )
    page.locator("#val-locscore.alarm").wait_for(timeout=30_000)
    assert "localization score" in page.locator("#val-locscore").get_attribute("title")
    assert unexpected_errors(page) == []


def test_drag_on_the_map_sets_the_initial_pose_like_rviz_2d_pose_estimate(setup):
    page, client, map_id = setup
    session_id = _localization_session(client, map_id, "loc-drag", **NO_RECOVERY)
    base = f"/api/v1/sessions/{session_id}"
    robot = Robot(client, session_id, seed=4)
    robot.drive(3)
    # Put it 6 m off and facing sideways, as if the robot had been started elsewhere.
    truth = robot.truth
    wrong = {"x": truth.x + 6.0, "y": truth.y, "theta": truth.theta + math.pi / 2}
    assert client.post(f"{base}/initial_pose", json=wrong).status_code == 200
    pose = robot.drive(2)
    assert math.hypot(pose["x"] - truth.x, pose["y"] - truth.y) > 3.0
    _watch(page, session_id)
    # A few low scores in the plot, in the alarm's red band.
    samples = "window.wardslam.live.localization.plot.samples.get('score').length"
    _wait(lambda: robot.drive(1) and page.evaluate(samples) >= 6)
    assert "alarm" in page.locator("#val-locscore").get_attribute("class")
    page.click("#pose-estimate")
    assert page.locator("#pose-estimate").get_attribute("aria-pressed") == "true"

    truth = robot.truth
    heading = truth.theta
    tip = (truth.x + 3.0 * math.cos(heading), truth.y + 3.0 * math.sin(heading))
    to_screen = "([x, y]) => window.wardslam.live.view.worldToScreen(x, y)"
    box = page.locator("#map-canvas").bounding_box()
    start = page.evaluate(to_screen, [truth.x, truth.y])
    end = page.evaluate(to_screen, list(tip))
    page.mouse.move(box["x"] + start[0], box["y"] + start[1])
    page.mouse.down()
    page.mouse.move(box["x"] + end[0], box["y"] + end[1], steps=8)
    page.wait_for_function("window.wardslam.live.localization.estimate?.dragged", timeout=10_000)
    page.wait_for_timeout(300)
    # The arrow is drawn while dragging: green pixels halfway along it.
    green = page.evaluate(
        """([x, y]) => {
            const data = document.getElementById('overlay-canvas').getContext('2d')
                .getImageData(Math.round(x * devicePixelRatio) - 2,
                              Math.round(y * devicePixelRatio) - 2, 5, 5).data;
            let n = 0;
            for (let k = 0; k < data.length; k += 4)
                if (data[k + 1] > 120 && data[k] < 80 && data[k + 3] > 200) n += 1;
            return n;
        }""",
        [(start[0] + end[0]) / 2, (start[1] + end[1]) / 2],
    )
    assert green > 0
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-pose-estimate.png"))
    page.mouse.up()
    assert page.locator("#pose-estimate").get_attribute("aria-pressed") == "false"

    # The next poses are where the drag said, not where the localizer was.
    def moved():
        pose = robot.drive(1)
        near = math.hypot(pose["x"] - robot.truth.x, pose["y"] - robot.truth.y) < 0.3
        return near and _heading_error(pose["theta"], robot.truth.theta) < 0.15 and pose

    pose = _wait(moved, timeout=30)
    assert client.get(base).json()["pose"]["positionInitialized"] is True, pose
    # Back on the map: the score leaves the alarm's band.
    _wait(lambda: robot.drive(1) and page.evaluate(samples) >= 14)
    page.locator("#val-locscore:not(.alarm)").wait_for(timeout=30_000)
    page.screenshot(path=str(ARTIFACTS / "dashboard-localization.png"))
    assert unexpected_errors(page) == []


def test_continue_in_localization_button_turns_a_mapping_session_into_localization(setup):
    page, client, map_id = setup
    body = {"robot_id": "map-1", "laser": _laser(), "config": {"filter": {"particles": 10}}}
    session_id = client.post("/api/v1/sessions", json=body).json()["id"]
    Robot(client, session_id, seed=5).drive(20)
    _watch(page, session_id)
    button = page.locator("#localize-button")
    button.wait_for(state="visible", timeout=30_000)
    assert page.locator("#card-locscore").is_hidden()
    page.locator("#inspector").screenshot(path=str(ARTIFACTS / "dashboard-handover.png"))
    # A taken name: the server's 409 message shows under the button.
    page.fill("#save-map-name", "ward")
    button.click()
    result = page.locator("#localize-result")
    _wait(lambda: "exists" in result.inner_text(), what=result.inner_text)
    assert client.get(f"/api/v1/sessions/{session_id}").json()["mode"] == "mapping"
    page.fill("#save-map-name", "ward-handover")
    button.click()
    session = _wait(
        lambda: (
            (s := client.get(f"/api/v1/sessions/{session_id}").json())["mode"] == "localization"
            and s
        )
    )
    saved = client.get(f"/api/v1/maps/{session['map_id']}").json()
    assert saved["name"] == "ward-handover"
    page.wait_for_function(
        "document.getElementById('localize-result').textContent.startsWith('Localizing')",
        timeout=30_000,
    )
    button.wait_for(state="hidden", timeout=30_000)
    page.locator("#pose-estimate").wait_for(state="visible", timeout=30_000)
