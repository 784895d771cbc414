"""The Orders view in headless Chromium: places and zones by clicking, an order from the form,
its route on the map, and cancel (issue 13). A screenshot goes to ``artifacts/``."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from slamcore.sim import hospital_places
from tests.delivery_fixtures import add_places, import_hospital
from tests.server_fixtures import running_server
from tests.test_dashboard import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS, VIEWPORT, unexpected_errors

pytestmark = pytest.mark.browser


def _canvas_click(page, x: float, y: float, meta: dict) -> None:
    """Click the Orders map at world point (x, y), with the view's own transform."""
    point = page.evaluate("([x, y]) => window.wardslam.orders.toScreen(x, y)", [x, y])
    box = page.locator("#orders-canvas").bounding_box()
    page.mouse.click(box["x"] + point[0], box["y"] + point[1])


def _wait(predicate, timeout: float = 30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError("condition never held")


def test_orders_view_adds_places_and_zones_by_clicking_and_creates_and_cancels_an_order(
    tmp_path,
):
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed")
    from playwright.sync_api import sync_playwright

    with running_server(tmp_path / "data", order_dwell_s=0.2) as server, server.client() as client:
        map_id = import_hospital(client, tmp_path)
        add_places(client, map_id)
        robot = {"robotId": "cart-9", "mapId": map_id, "x": 24.0, "y": 7.5}
        assert client.post("/api/v1/fleet/robots", json=robot).status_code == 200
        meta = client.get(f"/api/v1/maps/{map_id}").json()
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            page = browser.new_page(viewport=VIEWPORT)
            page.console_errors = []
            page.on("pageerror", lambda error: page.console_errors.append(f"uncaught: {error}"))
            page.goto(server.url)
            page.click(".tab[data-view=orders]")
            page.wait_for_function(
                "document.querySelectorAll('#order-pickup option').length >= "
                f"{len(hospital_places())}",
                timeout=30_000,
            )
            # A place by clicking on the map.
            page.fill("#place-name", "lab-2")
            page.select_option("#place-kind", "storage")
            page.click("#mode-place")
            _canvas_click(page, 40.0, 7.5, meta)
            place_url = f"/api/v1/maps/{map_id}/places/lab-2"
            place = _wait(lambda: (r := client.get(place_url)).status_code == 200 and r.json())
            assert place["kind"] == "storage"
            assert abs(place["x"] - 40.0) < 0.3 and abs(place["y"] - 7.5) < 0.3
            # Moved with its Move button and a click on its new spot.
            page.locator("#places-list li", has_text="lab-2").locator(
                "button", has_text="Move"
            ).click()
            _canvas_click(page, 44.0, 7.5, meta)
            moved = _wait(lambda: abs(client.get(place_url).json()["x"] - 44.0) < 0.3)
            assert moved and client.get(place_url).json()["kind"] == "storage"
            # A keep-out zone by three clicks and Finish.
            page.click("#mode-zone")
            for x, y in ((30.0, 6.5), (31.0, 6.5), (31.0, 8.5)):
                _canvas_click(page, x, y, meta)
            page.click("#zone-finish")
            zones = _wait(lambda: client.get(f"/api/v1/maps/{map_id}/zones").json()["zones"])
            assert len(zones[0]["polygon"]) == 3
            page.locator("#places-list li", has_text="keep-out").wait_for(timeout=30_000)
            # An order from the form: its row appears and its route is drawn.
            page.select_option("#order-pickup", "pharmacy")
            page.select_option("#order-dropoff", "day-room")
            page.select_option("#order-robot", "cart-9")
            page.click("#order-submit")
            row = page.locator("#orders-table tbody tr").first
            row.locator(".order-status.active").wait_for(timeout=30_000)
            assert "pharmacy → day-room" in row.inner_text()
            page.wait_for_function(
                "window.wardslam.orders.robots[0]?.route.length > 1", timeout=30_000
            )
            page.wait_for_timeout(500)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard-orders.png"), full_page=True)
            # Drawn in the route colour: samples along every segment of the route.
            blue = page.evaluate(
                """() => {
                    const view = window.wardslam.orders;
                    const route = view.robots[0].route;
                    const context = view.canvas.getContext('2d');
                    const dpr = window.devicePixelRatio || 1;
                    let blue = 0;
                    for (let i = 1; i < route.length; i++) {
                        for (const t of [0.3, 0.5, 0.7]) {
                            const x = route[i - 1][0] + t * (route[i][0] - route[i - 1][0]);
                            const y = route[i - 1][1] + t * (route[i][1] - route[i - 1][1]);
                            const [sx, sy] = view.toScreen(x, y);
                            const px = Math.round(sx * dpr) - 1, py = Math.round(sy * dpr) - 1;
                            const data = context.getImageData(px, py, 3, 3).data;
                            for (let k = 0; k < data.length; k += 4)
                                if (data[k + 2] > 180 && data[k] < 90) { blue += 1; break; }
                        }
                    }
                    return blue;
                }"""
            )
            assert blue > 0
            row.locator("button", has_text="Cancel").click()
            row.locator(".order-status.cancelled").wait_for(timeout=30_000)
            assert unexpected_errors(page) == []
            browser.close()
        orders = client.get("/api/v1/fleet/orders").json()["orders"]
        assert [o["status"] for o in orders] == ["cancelled"]
