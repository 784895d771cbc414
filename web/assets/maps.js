// Maps gallery: saved maps with thumbnails, downloads (YAML/PGM/PNG), delete and import.

import { api, blobUrl, download } from "./api.js";
import { $, formatTime, toast } from "./ui.js";

export class MapsPanel {
  constructor(dashboard) {
    this.dashboard = dashboard;
    this.thumbs = new Map(); // map id -> object URL
    $("#import-toggle").addEventListener("click", () => $("#import-card").classList.toggle("hidden"));
    $("#import-form").addEventListener("submit", (event) => {
      event.preventDefault();
      this.importMap();
    });
  }

  async refresh() {
    let maps;
    try {
      maps = (await api("maps")).maps || [];
    } catch (error) {
      if (error.status !== 401) this.dashboard.reportOnce("maps", "Cannot list maps", error.message);
      return;
    }
    this.dashboard.clearReport("maps");
    $("#server-maps").textContent = String(maps.length);
    const gallery = $("#gallery");
    gallery.replaceChildren();
    if (!maps.length) {
      const empty = document.createElement("div");
      empty.className = "empty";
      empty.style.gridColumn = "1 / -1";
      empty.textContent = "No saved maps yet. Save one from the live view, or import a ROS map.";
      gallery.append(empty);
      return;
    }
    maps.sort((a, b) => (b.created_at ?? 0) - (a.created_at ?? 0));
    for (const map of maps) gallery.append(this.card(map));
  }

  card(map) {
    const card = document.createElement("article");
    card.className = "card map-card";
    card.dataset.mapId = map.id;
    card.dataset.mapName = map.name;
    const widthM = (map.width * map.resolution).toFixed(1);
    const heightM = (map.height * map.resolution).toFixed(1);
    card.innerHTML = `
      <div class="thumb"><img alt=""></div>
      <div class="map-card-body">
        <div class="map-card-name"></div>
        <div class="map-card-meta">${widthM} × ${heightM} m · ${Math.round(map.resolution * 100)} cm cells</div>
        <div class="map-card-meta source"></div>
        <div class="map-card-actions">
          <button class="btn small" data-file="yaml">YAML</button>
          <button class="btn small" data-file="pgm">PGM</button>
          <button class="btn small" data-file="png">PNG</button>
          <button class="btn small danger" data-action="delete" style="margin-left:auto">Delete</button>
        </div>
      </div>`;
    card.querySelector(".map-card-name").textContent = map.name;
    card.querySelector(".source").textContent = `${map.source || "saved"} · ${formatTime(map.created_at)}`;
    card.querySelector("img").alt = `Preview of ${map.name}`;
    this.loadThumb(map, card.querySelector("img"));
    for (const button of card.querySelectorAll("[data-file]")) {
      const ext = button.dataset.file;
      button.addEventListener("click", () =>
        download(`maps/${encodeURIComponent(map.id)}.${ext}`, `${map.name}.${ext}`).catch((error) =>
          toast(`Could not download ${ext.toUpperCase()}`, error.message, "error"),
        ),
      );
    }
    card.querySelector("[data-action=delete]").addEventListener("click", () => this.remove(map));
    return card;
  }

  async loadThumb(map, img) {
    try {
      if (!this.thumbs.has(map.id)) this.thumbs.set(map.id, await blobUrl(`maps/${encodeURIComponent(map.id)}.png`));
      img.src = this.thumbs.get(map.id);
    } catch {
      img.replaceWith(Object.assign(document.createElement("span"), { className: "muted", textContent: "no preview" }));
    }
  }

  async remove(map) {
    if (!confirm(`Delete the map “${map.name}”? This cannot be undone.`)) return;
    try {
      await api(`maps/${encodeURIComponent(map.id)}`, { method: "DELETE" });
      toast("Map deleted", map.name, "ok");
      this.refresh();
    } catch (error) {
      toast("Could not delete the map", error.message, "error");
    }
  }

  async importMap() {
    const yaml = $("#import-yaml").files[0];
    const image = $("#import-image").files[0];
    if (!yaml || !image) {
      toast("Choose both files", "A ROS map is a YAML file plus its PGM or PNG image.", "error");
      return;
    }
    const form = new FormData();
    form.append("yaml_file", yaml);
    form.append("image_file", image);
    const name = $("#import-name").value.trim() || yaml.name.replace(/\.ya?ml$/i, "").replace(/[^A-Za-z0-9_.-]/g, "-");
    form.append("name", name);
    try {
      const map = await api("maps/import", { method: "POST", form });
      toast("Map imported", map.name, "ok");
      $("#import-form").reset();
      $("#import-card").classList.add("hidden");
      this.refresh();
    } catch (error) {
      toast("Could not import the map", error.message, "error");
    }
  }
}
