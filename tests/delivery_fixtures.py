"""The hospital ward as a saved map with its places, set up over a real server's API (issue 13
tests: deliveries, courier, Orders view, persistence)."""

from __future__ import annotations

from slamcore.grid import save_ros_map
from slamcore.sim import hospital_places, make_world


def import_hospital(client, tmp_path) -> str:
    """Import the true hospital ward as a saved map; its id."""
    world = make_world("hospital", seed=0)
    save_ros_map(world.to_occupancy_grid(), tmp_path / "ward.yaml")
    files = {
        "yaml_file": ("ward.yaml", (tmp_path / "ward.yaml").read_bytes()),
        "image_file": ("ward.pgm", (tmp_path / "ward.pgm").read_bytes()),
    }
    response = client.post("/api/v1/maps/import", data={"name": "ward"}, files=files)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def add_places(client, map_id: str) -> None:
    for place in hospital_places():
        response = client.post(f"/api/v1/maps/{map_id}/places", json=place)
        assert response.status_code == 201, response.text
