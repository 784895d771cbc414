// Orders view: deliveries on a saved map (VDA 5050-shaped orders from /api/v1/fleet), the map's
// places and keep-out zones (added by clicking on the map), robot routes and progress. The same
// places, zones and routes are drawn on the live map as an extra overlay layer.

import { api, blobUrl, wsUrl } from "./api.js";
import { $, toast } from "./ui.js";

const COLORS = {
  place: "#0e7490",
  pick: "#16a34a",
  drop: "#ea580c",
  zone: "rgba(220, 38, 38, 0.22)",
  zoneEdge: "#dc2626",
  route: "#2563eb",
  robot: "#7c3aed",
  draft: "#dc2626",
};
const RECONNECT_MS = 2000;

export class OrdersPanel {
  constructor(dashboard) {
    this.dashboard = dashboard;
    this.maps = [];
    this.mapId = null;
    this.meta = null;
    this.places = [];
    this.zones = [];
    this.robots = [];
    this.orders = [];
    this.image = null;
    this.mode = "none"; // "place" | "zone": what a click on the map adds
    this.draft = []; // zone vertices being drawn
    this.canvas = $("#orders-canvas");
    this.installForm();
    this.canvas.addEventListener("click", (event) => this.clickMap(event));
    new ResizeObserver(() => this.draw()).observe(this.canvas.parentElement);
  }

  start() {
    this.refreshMaps();
    this.connect();
  }

  // ---- data ----

  async refreshMaps() {
    try {
      this.maps = (await api("maps")).maps || [];
    } catch (error) {
      return;
    }
    const select = $("#orders-map");
    const keep = this.mapId;
    select.replaceChildren(...this.maps.map((m) => new Option(m.name, m.id)));
    const fleetMap = this.robots[0]?.agvPosition?.mapId;
    const chosen = this.maps.find((m) => m.id === keep) || this.maps.find((m) => m.id === fleetMap) || this.maps[0];
    if (chosen) {
      select.value = chosen.id;
      if (chosen.id !== this.mapId) await this.openMap(chosen.id);
    }
  }

  async openMap(mapId) {
    this.mapId = mapId;
    this.meta = this.maps.find((m) => m.id === mapId) || null;
    this.image = null;
    const image = new Image();
    image.onload = () => {
      this.image = image;
      this.draw();
    };
    image.src = await blobUrl(`maps/${mapId}.png`);
    await this.refreshFeatures();
  }

  async refreshFeatures() {
    if (!this.mapId) return;
    const [places, zones] = await Promise.all([
      api(`maps/${this.mapId}/places`),
      api(`maps/${this.mapId}/zones`),
    ]);
    this.places = places.places;
    this.zones = zones.zones;
    const options = this.places.map((p) => new Option(`${p.name} (${p.kind})`, p.name));
    const [pickup, dropoff] = [$("#order-pickup").value, $("#order-dropoff").value];
    $("#order-pickup").replaceChildren(...options.map((o) => o.cloneNode(true)));
    $("#order-dropoff").replaceChildren(...options);
    if (this.places.length > 1) $("#order-dropoff").selectedIndex = 1;
    // Keep what the user chose when the list is refreshed.
    if (this.places.some((p) => p.name === pickup)) $("#order-pickup").value = pickup;
    if (this.places.some((p) => p.name === dropoff)) $("#order-dropoff").value = dropoff;
    this.renderPlaces();
    this.draw();
    this.dashboard.live?.view && (this.dashboard.live.view.overlayDirty = true);
  }

  connect() {
    const socket = new WebSocket(wsUrl("fleet/stream"));
    socket.onmessage = (event) => {
      const message = JSON.parse(event.data);
      if (message.type !== "fleet") return;
      this.robots = message.robots;
      this.orders = message.orders;
      this.renderOrders();
      this.renderRobots();
      this.draw();
      const view = this.dashboard.live?.view;
      if (view) view.overlayDirty = true;
    };
    socket.onclose = () => setTimeout(() => this.connect(), RECONNECT_MS);
    this.socket = socket;
  }

  // ---- forms ----

  installForm() {
    $("#orders-map").addEventListener("change", (event) => this.openMap(event.target.value));
    $("#order-form").addEventListener("submit", async (event) => {
      event.preventDefault();
      const body = {
        mapId: this.mapId,
        pickup: $("#order-pickup").value,
        dropoff: $("#order-dropoff").value,
      };
      const robot = $("#order-robot").value;
      if (robot) body.robotId = robot;
      try {
        const order = await api("fleet/deliveries", { method: "POST", json: body });
        toast("Order created", `${order.orderId} for ${order.robotId}`);
      } catch (error) {
        toast("Cannot create the order", error.message, "error");
      }
    });
    for (const mode of ["place", "zone"]) {
      $(`#mode-${mode}`).addEventListener("click", () => this.setMode(this.mode === mode ? "none" : mode));
    }
    $("#zone-finish").addEventListener("click", () => this.finishZone());
  }

  setMode(mode) {
    this.mode = mode;
    this.draft = [];
    $("#mode-place").classList.toggle("primary", mode === "place");
    $("#mode-zone").classList.toggle("primary", mode === "zone");
    $("#zone-finish").classList.toggle("hidden", mode !== "zone");
    $("#orders-hint").textContent = {
      none: "",
      place: "Click on the map where the place is (a name the map has moves that place).",
      zone: "Click the corners of the keep-out zone, then Finish zone.",
    }[mode];
    this.draw();
  }

  async clickMap(event) {
    if (this.mode === "none" || !this.meta) return;
    const rect = this.canvas.getBoundingClientRect();
    const [x, y] = this.toWorld(event.clientX - rect.left, event.clientY - rect.top);
    if (this.mode === "zone") {
      this.draft.push([round(x), round(y)]);
      this.draw();
      return;
    }
    const name = $("#place-name").value.trim();
    if (!name) {
      toast("Name the place first", "Type a name in the Place name field.", "error");
      return;
    }
    const existing = this.places.find((p) => p.name === name);
    const body = { name, kind: $("#place-kind").value, x: round(x), y: round(y), theta: existing?.theta ?? 0 };
    try {
      // A name the map has already moves that place; a new name adds one.
      if (existing) {
        await api(`maps/${this.mapId}/places/${encodeURIComponent(name)}`, { method: "PUT", json: body });
      } else {
        await api(`maps/${this.mapId}/places`, { method: "POST", json: body });
      }
      $("#place-name").value = "";
      this.setMode("none");
      await this.refreshFeatures();
    } catch (error) {
      toast("Cannot add the place", error.message, "error");
    }
  }

  async finishZone() {
    if (this.draft.length < 3) {
      toast("A zone needs three corners", "Click at least three points on the map.", "error");
      return;
    }
    try {
      await api(`maps/${this.mapId}/zones`, { method: "POST", json: { polygon: this.draft } });
      this.setMode("none");
      await this.refreshFeatures();
    } catch (error) {
      toast("Cannot add the zone", error.message, "error");
    }
  }

  async removePlace(name) {
    await api(`maps/${this.mapId}/places/${encodeURIComponent(name)}`, { method: "DELETE" });
    await this.refreshFeatures();
  }

  async removeZone(id) {
    await api(`maps/${this.mapId}/zones/${id}`, { method: "DELETE" });
    await this.refreshFeatures();
  }

  async cancel(orderId) {
    try {
      await api(`fleet/orders/${encodeURIComponent(orderId)}/cancel`, { method: "POST" });
    } catch (error) {
      toast("Cannot cancel", error.message, "error");
    }
  }

  // ---- lists ----

  renderOrders() {
    const body = $("#orders-table tbody");
    const rows = this.orders.slice().reverse().map((order) => {
      const row = document.createElement("tr");
      row.dataset.orderId = order.orderId;
      const reached = order.nodes.filter((n) => n.reached_at != null).length;
      const stops = order.nodes.map((n) => n.nodeId).join(" → ");
      row.innerHTML = `<td class="mono"></td><td></td><td></td><td><span class="order-status"></span></td>
        <td class="num">${reached}/${order.nodes.length}</td><td></td>`;
      const cells = row.querySelectorAll("td");
      cells[0].textContent = order.orderId;
      cells[1].textContent = order.robotId || "—";
      cells[2].textContent = stops;
      const status = cells[3].firstElementChild;
      status.textContent = order.status;
      status.className = `order-status ${order.status}`;
      if (order.errors?.length) status.title = order.errors.map((e) => e.errorDescription).join("; ");
      if (["queued", "active", "paused"].includes(order.status)) {
        const button = document.createElement("button");
        button.className = "btn small danger";
        button.textContent = "Cancel";
        button.addEventListener("click", () => this.cancel(order.orderId));
        cells[5].append(button);
      }
      return row;
    });
    body.replaceChildren(...rows);
    $("#orders-count").textContent = `${this.orders.length}`;
  }

  renderRobots() {
    const select = $("#order-robot");
    const current = select.value;
    select.replaceChildren(new Option("Nearest idle robot", ""), ...this.robots.map((r) => new Option(r.serialNumber, r.serialNumber)));
    select.value = current;
    const list = $("#fleet-robots");
    list.replaceChildren(...this.robots.map((robot) => {
      const item = document.createElement("li");
      const what = robot.paused ? "paused" : robot.driving ? `driving to ${robot.nodeStates[0]?.nodeId ?? "?"}` : robot.orderId ? "at a stop" : "idle";
      item.textContent = `${robot.serialNumber}: ${what}`;
      if (robot.errors.length) item.textContent += ` (${robot.errors.map((e) => e.errorType).join(", ")})`;
      if (robot.queue.length) item.textContent += ` · ${robot.queue.length} queued`;
      return item;
    }));
  }

  renderPlaces() {
    const list = $("#places-list");
    const items = this.places.map((place) => {
      const item = document.createElement("li");
      item.textContent = `${place.name} · ${place.kind} (${place.x.toFixed(1)}, ${place.y.toFixed(1)})`;
      const edit = document.createElement("button");
      edit.className = "btn small ghost";
      edit.textContent = "Move";
      edit.title = `Move ${place.name}: click its new spot on the map`;
      edit.addEventListener("click", () => {
        $("#place-name").value = place.name;
        $("#place-kind").value = place.kind;
        this.setMode("place");
      });
      item.append(edit);
      const button = document.createElement("button");
      button.className = "btn small ghost";
      button.textContent = "×";
      button.title = `Remove ${place.name}`;
      button.addEventListener("click", () => this.removePlace(place.name));
      item.append(button);
      return item;
    });
    for (const zone of this.zones) {
      const item = document.createElement("li");
      item.textContent = `keep-out ${zone.name || zone.id} (${zone.polygon.length} corners)`;
      const button = document.createElement("button");
      button.className = "btn small ghost";
      button.textContent = "×";
      button.addEventListener("click", () => this.removeZone(zone.id));
      item.append(button);
      items.push(item);
    }
    list.replaceChildren(...items);
  }

  // ---- drawing ----

  /** Screen transform of the Orders map: the PNG fitted into the canvas, north up. */
  fitTransform() {
    const meta = this.meta;
    const { width, height } = this.canvas.getBoundingClientRect();
    const scale = Math.min(width / (meta.width * meta.resolution), height / (meta.height * meta.resolution));
    const left = (width - meta.width * meta.resolution * scale) / 2;
    const top = (height - meta.height * meta.resolution * scale) / 2;
    return { scale, left, top };
  }

  toScreen(x, y) {
    const meta = this.meta;
    const { scale, left, top } = this.fitTransform();
    const yTop = meta.origin[1] + meta.height * meta.resolution;
    return [left + (x - meta.origin[0]) * scale, top + (yTop - y) * scale];
  }

  toWorld(sx, sy) {
    const meta = this.meta;
    const { scale, left, top } = this.fitTransform();
    const yTop = meta.origin[1] + meta.height * meta.resolution;
    return [meta.origin[0] + (sx - left) / scale, yTop - (sy - top) / scale];
  }

  draw() {
    const canvas = this.canvas;
    if (this.meta && canvas.clientWidth > 0) {
      // The card takes the map's aspect ratio (within limits), so the map fills it.
      const aspect = this.meta.height / this.meta.width;
      const wanted = Math.round(Math.min(560, Math.max(220, canvas.clientWidth * aspect + 24)));
      const card = canvas.parentElement;
      if (Math.abs(card.clientHeight - wanted) > 2) card.style.height = `${wanted}px`;
    }
    const { width, height } = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.max(1, Math.round(width * dpr));
    canvas.height = Math.max(1, Math.round(height * dpr));
    const context = canvas.getContext("2d");
    context.setTransform(dpr, 0, 0, dpr, 0, 0);
    context.clearRect(0, 0, width, height);
    if (!this.meta) return;
    if (this.image) {
      const [left, top] = this.toScreen(this.meta.origin[0], this.meta.origin[1] + this.meta.height * this.meta.resolution);
      const { scale } = this.fitTransform();
      context.imageSmoothingEnabled = false;
      context.drawImage(this.image, left, top, this.meta.width * this.meta.resolution * scale, this.meta.height * this.meta.resolution * scale);
    }
    this.drawLayer(context, (x, y) => this.toScreen(x, y), this.mapId);
    if (this.draft.length) {
      context.strokeStyle = COLORS.draft;
      context.setLineDash([4, 3]);
      context.beginPath();
      this.draft.forEach(([x, y], i) => {
        const [sx, sy] = this.toScreen(x, y);
        if (i === 0) context.moveTo(sx, sy);
        else context.lineTo(sx, sy);
      });
      context.stroke();
      context.setLineDash([]);
    }
  }

  /** Places, zones, routes and robots of map ``mapId`` in any view's screen transform. */
  drawLayer(context, toScreen, mapId) {
    if (!mapId || mapId !== this.mapId) return;
    for (const zone of this.zones) {
      context.fillStyle = COLORS.zone;
      context.strokeStyle = COLORS.zoneEdge;
      context.lineWidth = 1.5;
      context.beginPath();
      zone.polygon.forEach(([x, y], i) => {
        const [sx, sy] = toScreen(x, y);
        if (i === 0) context.moveTo(sx, sy);
        else context.lineTo(sx, sy);
      });
      context.closePath();
      context.fill();
      context.stroke();
    }
    for (const robot of this.robots) {
      if (robot.agvPosition.mapId !== mapId) continue;
      if (robot.route.length > 1) {
        context.strokeStyle = COLORS.route;
        context.lineWidth = 2.5;
        context.beginPath();
        robot.route.forEach(([x, y], i) => {
          const [sx, sy] = toScreen(x, y);
          if (i === 0) context.moveTo(sx, sy);
          else context.lineTo(sx, sy);
        });
        context.stroke();
      }
      for (const node of robot.nodeStates) {
        const [sx, sy] = toScreen(node.nodePosition.x, node.nodePosition.y);
        context.strokeStyle = COLORS.route;
        context.lineWidth = 2;
        context.beginPath();
        context.arc(sx, sy, 9, 0, 2 * Math.PI);
        context.stroke();
      }
      const { x, y, theta } = robot.agvPosition;
      const [sx, sy] = toScreen(x, y);
      context.fillStyle = COLORS.robot;
      context.beginPath();
      context.moveTo(sx + 10 * Math.cos(theta), sy - 10 * Math.sin(theta));
      context.lineTo(sx + 6 * Math.cos(theta + 2.4), sy - 6 * Math.sin(theta + 2.4));
      context.lineTo(sx + 6 * Math.cos(theta - 2.4), sy - 6 * Math.sin(theta - 2.4));
      context.closePath();
      context.fill();
      context.font = "11px system-ui, sans-serif";
      context.fillText(robot.serialNumber, sx + 9, sy + 14);
    }
    context.font = "11px system-ui, sans-serif";
    for (const place of this.places) {
      const [sx, sy] = toScreen(place.x, place.y);
      context.fillStyle = COLORS.place;
      context.beginPath();
      context.arc(sx, sy, 4, 0, 2 * Math.PI);
      context.fill();
      context.fillStyle = "#0f172a";
      context.fillText(place.name, sx + 6, sy - 6);
    }
  }

  /** The live map's extra overlay layer: this panel's map drawn over the watched session. */
  liveLayer() {
    return (view, context) => {
      const session = this.dashboard.sessions.find((s) => s.id === this.dashboard.selectedId);
      this.drawLayer(context, (x, y) => view.worldToScreen(x, y), session?.map_id);
    };
  }
}

function round(value) {
  return Math.round(value * 100) / 100;
}
