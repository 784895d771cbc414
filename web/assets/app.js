// WardSLAM dashboard: wires the views together. Talks to the server over /api/v1 only.

import { api, getToken, setToken, setUnauthorizedHandler } from "./api.js";
import { LivePanel } from "./live.js";
import { MapsPanel } from "./maps.js";
import { OrdersPanel } from "./orders.js";
import { ReplayPanel } from "./replay.js";
import { $, formatNumber, toast } from "./ui.js";

const SESSION_POLL_MS = 2000;
const HEALTH_POLL_MS = 5000;

class Dashboard {
  constructor() {
    this.config = { auth_required: false, viser_url: null, version: "" };
    this.sessions = [];
    this.selectedId = null;
    this.view = "live";
    this.live = new LivePanel(this);
    this.replay = new ReplayPanel(this);
    this.maps = new MapsPanel(this);
    this.orders = new OrdersPanel(this);
    this.live.view.extraLayers.push(this.orders.liveLayer());
    this.installTabs();
    this.installAuth();
  }

  async start() {
    try {
      this.config = await api("config");
    } catch (error) {
      toast("Cannot load the server configuration", error.message, "error");
    }
    $("#version").textContent = this.config.version ? `v${this.config.version}` : "";
    if (this.config.auth_required) {
      $("#token-button").classList.remove("hidden");
      if (!getToken()) {
        this.askToken();
        return;
      }
    }
    this.afterAuth();
  }

  afterAuth() {
    if (this.started) return;
    this.started = true;
    const hash = new URLSearchParams(location.hash.slice(1));
    if (hash.get("session")) this.selectedId = hash.get("session");
    if (hash.get("view")) this.showView(hash.get("view"));
    this.refreshSessions();
    setInterval(() => this.refreshSessions(), SESSION_POLL_MS);
    this.refreshHealth();
    setInterval(() => this.refreshHealth(), HEALTH_POLL_MS);
    this.replay.start();
    this.maps.refresh();
    this.orders.start();
  }

  // ---- auth ----

  installAuth() {
    setUnauthorizedHandler(() => this.askToken());
    $("#token-button").addEventListener("click", () => this.askToken());
    $("#token-form").addEventListener("submit", (event) => {
      event.preventDefault();
      setToken($("#token-input").value.trim());
      $("#token-modal").classList.add("hidden");
      if (this.started) {
        this.refreshSessions();
        this.live.reconnect();
      } else {
        this.afterAuth();
      }
    });
  }

  askToken() {
    const modal = $("#token-modal");
    if (!modal.classList.contains("hidden")) return;
    modal.classList.remove("hidden");
    $("#token-input").value = "";
    $("#token-input").focus();
  }

  // ---- tabs ----

  installTabs() {
    for (const tab of document.querySelectorAll(".tab")) {
      tab.addEventListener("click", () => this.showView(tab.dataset.view));
    }
  }

  showView(name) {
    if (!document.getElementById(`view-${name}`)) return;
    this.view = name;
    for (const tab of document.querySelectorAll(".tab")) {
      tab.setAttribute("aria-selected", String(tab.dataset.view === name));
    }
    for (const section of document.querySelectorAll("main > .view")) {
      section.classList.toggle("hidden", section.id !== `view-${name}`);
    }
    if (name === "maps") this.maps.refresh();
    if (name === "orders") this.orders.refreshMaps();
    if (name === "viewer3d") this.showViewer3d();
    this.writeHash();
  }

  writeHash() {
    const params = new URLSearchParams();
    if (this.view !== "live") params.set("view", this.view);
    if (this.selectedId) params.set("session", this.selectedId);
    const text = params.toString();
    history.replaceState(null, "", text ? `#${text}` : location.pathname);
  }

  viserUrl() {
    const url = this.config.viser_url;
    if (!url) return null;
    try {
      const parsed = new URL(url, location.href);
      // A server bound to 0.0.0.0 or loopback reports that host; the browser knows better.
      if (["0.0.0.0", "::", "[::]"].includes(parsed.hostname)) parsed.hostname = location.hostname;
      return parsed.toString();
    } catch {
      return url;
    }
  }

  showViewer3d() {
    const url = this.viserUrl();
    const frame = $("#viser-frame");
    const link = $("#viser-open");
    if (!url) {
      $("#viser-note").textContent = "The 3-D view is off on this server (SLAM_VISER_ENABLED=false).";
      link.classList.add("hidden");
      frame.classList.add("hidden");
      return;
    }
    link.href = url;
    // Load the embedded viewer only when the tab is opened: it is a WebGL page of its own.
    if (frame.getAttribute("src") !== url) frame.setAttribute("src", url);
  }

  async refreshHealth() {
    const label = $("#server-ready");
    try {
      const response = await fetch("/readyz", { cache: "no-store" });
      label.textContent = response.ok ? "ready" : "warming up";
      label.style.color = response.ok ? "var(--ok)" : "var(--warn)";
    } catch {
      label.textContent = "unreachable";
      label.style.color = "var(--bad)";
    }
  }

  // ---- sessions ----

  async refreshSessions() {
    try {
      const body = await api("sessions");
      this.sessions = body.sessions || [];
    } catch (error) {
      if (error.status !== 401) this.reportOnce("sessions", "Cannot list robots", error.message);
      return;
    }
    this.clearReport("sessions");
    if (this.selectedId && !this.sessions.some((s) => s.id === this.selectedId)) {
      // The watched session was stopped: fall back to another one, or to the empty view.
      this.selectedId = null;
      this.live.close();
      this.writeHash();
    }
    if (!this.selectedId && this.sessions.length) {
      const running = this.sessions.find((s) => s.status === "running") || this.sessions[0];
      this.selectedId = running.id;
    }
    if (this.selectedId && this.live.sessionId !== this.selectedId) this.select(this.selectedId);
    this.renderSessions();
    const current = this.sessions.find((s) => s.id === this.selectedId);
    if (current) this.live.updateSession(current);
  }

  renderSessions() {
    const list = $("#session-list");
    $("#session-count").textContent = this.sessions.length ? `${this.sessions.length}` : "";
    list.replaceChildren();
    if (!this.sessions.length) {
      const empty = document.createElement("li");
      empty.className = "empty";
      empty.textContent = "No robots connected. Start one with slam serve --demo, or replay a log.";
      list.append(empty);
      return;
    }
    for (const session of this.sessions) {
      const selected = session.id === this.selectedId;
      list.append(sessionItem(session, selected, () => this.select(session.id)));
    }
  }

  select(sessionId) {
    if (this.selectedId === sessionId && this.live.sessionId === sessionId) return;
    this.selectedId = sessionId;
    this.live.open(sessionId, this.sessions.find((s) => s.id === sessionId));
    this.renderSessions();
    this.writeHash();
  }

  // ---- one message per failing source, not one per poll ----

  reportOnce(key, title, message) {
    this.reported ??= new Set();
    if (this.reported.has(key)) return;
    this.reported.add(key);
    toast(title, message, "error");
  }

  clearReport(key) {
    this.reported?.delete(key);
  }
}

function sessionItem(session, selected, onClick) {
  const stats = session.stats || {};
  const item = document.createElement("li");
  item.className = "session";
  item.dataset.sessionId = session.id;
  item.setAttribute("aria-current", String(selected));
  item.tabIndex = 0;
  item.addEventListener("click", onClick);
  item.addEventListener("keydown", (event) => event.key === "Enter" && onClick());
  const mode = session.job_id ? "replay" : session.mode;
  const lag = stats.processing_lag_s;
  const drops = stats.scans_dropped ?? 0;
  item.innerHTML = `
    <div class="session-top">
      <span class="status-dot ${escapeAttr(session.status)}" title="${escapeAttr(session.status)}"></span>
      <span class="session-name"></span>
      <span class="badge ${escapeAttr(mode)}">${escapeHtml(mode)}</span>
    </div>
    <div class="session-stats">
      <div class="stat"><span class="stat-label">scans/s</span><span class="stat-value">${formatNumber(stats.scans_per_s, 1)}</span></div>
      <div class="stat"><span class="stat-label">lag</span><span class="stat-value${lag > 0.5 ? " warn" : ""}">${lag == null ? "—" : `${Math.round(lag * 1000)} ms`}</span></div>
      <div class="stat"><span class="stat-label">drops</span><span class="stat-value${drops > 0 ? " warn" : ""}">${drops}</span></div>
      <div class="stat"><span class="stat-label">N_eff</span><span class="stat-value">${formatNumber(session.n_effective, 1)}</span></div>
    </div>`;
  item.querySelector(".session-name").textContent = session.robot_id;
  item.title = `${session.robot_id} · ${session.status} · ${stats.scans_processed ?? 0} scans processed`;
  return item;
}

function escapeHtml(text) {
  return String(text ?? "").replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

const escapeAttr = escapeHtml;

const dashboard = new Dashboard();
window.wardslam = dashboard;
dashboard.start();
