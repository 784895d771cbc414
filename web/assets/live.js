// Live map panel: one session's stream drawn on the map view, its pose read-out and live plots.

import { api } from "./api.js";
import { LocalizationTools } from "./localization.js";
import { MapView, degradationDegree, niceScaleBar } from "./mapview.js";
import { SERIES_COLORS, TimeSeriesPlot } from "./plots.js";
import { SessionStream } from "./stream.js";
import { $, formatNumber, toast } from "./ui.js";

const STATE_LABELS = {
  connecting: ["Connecting…", "warn"],
  live: ["Live", "ok"],
  reconnecting: ["Reconnecting…", "warn"],
  ended: ["Session ended", ""],
  unauthorized: ["Token refused", "bad"],
  closed: ["No session", ""],
};

function formatMs(ms) {
  if (ms == null || !Number.isFinite(ms)) return "—";
  return ms >= 1000 ? `${(ms / 1000).toFixed(2)} s` : `${ms.toFixed(1)} ms`;
}

export class LivePanel {
  constructor(dashboard) {
    this.dashboard = dashboard;
    this.sessionId = null;
    this.stream = null;
    this.firstPoseAt = null;
    this.lastPoseAt = 0;
    this.view = new MapView($("#map-wrap"), $("#map-canvas"), $("#overlay-canvas"), {
      onCursor: (x, y, cell) => this.showCursor(x, y, cell),
      onViewChange: (scale) => this.showScale(scale),
    });
    this.plots = {
      neff: new TimeSeriesPlot($("#plot-neff"), {
        series: [{ key: "n_effective", color: SERIES_COLORS[0], label: "N_eff" }],
        min: 0,
        fill: true,
      }),
      latency: new TimeSeriesPlot($("#plot-latency"), {
        series: [
          { key: "latency", color: SERIES_COLORS[0], label: "receive → pose" },
          { key: "elapsed", color: SERIES_COLORS[1], label: "engine" },
        ],
        min: 0,
        unit: " ms",
      }),
      score: new TimeSeriesPlot($("#plot-score"), {
        series: [{ key: "match_score", color: SERIES_COLORS[3], label: "score" }],
        fill: true,
      }),
      weights: new TimeSeriesPlot($("#plot-weights"), { series: [], min: 0, max: 1 }),
      degradation: new TimeSeriesPlot($("#plot-degradation"), {
        series: [{ key: "degree", color: SERIES_COLORS[2], label: "degree" }],
        min: 0,
        max: 1,
        bands: (value) => (value >= 0.5 ? "rgba(217, 119, 6, 0.10)" : null),
      }),
    };
    this.localization = new LocalizationTools(this);
    this.installControls();
    setInterval(() => this.showPoseAge(), 1000);
  }

  installControls() {
    for (const name of ["scan", "trail", "loops", "particles", "grid"]) {
      const input = $(`#layer-${name}`);
      input.addEventListener("change", () => this.view.setLayer(name, input.checked));
      this.view.setLayer(name, input.checked);
    }
    $("#follow-robot").addEventListener("change", (event) => {
      this.view.follow = event.target.checked;
      if (this.view.pose && this.view.follow) this.view.keepInView(this.view.pose.x, this.view.pose.y);
    });
    $("#fit-map").addEventListener("click", () => {
      this.view.autoFit = true;
      this.view.fit();
    });
    $("#save-map-form").addEventListener("submit", (event) => {
      event.preventDefault();
      this.saveMap();
    });
  }

  close() {
    if (this.stream) this.stream.close();
    this.stream = null;
    this.sessionId = null;
    this.view.reset();
    $("#map-title-name").textContent = "No robot selected";
    $("#map-title-meta").textContent = "";
    $("#map-empty").innerHTML = "<strong>No robot selected</strong><span>Choose a robot on the left to watch its map grow.</span>";
    $("#map-empty").classList.remove("hidden");
  }

  open(sessionId, session) {
    if (this.stream) this.stream.close();
    this.sessionId = sessionId;
    this.view.reset();
    for (const plot of Object.values(this.plots)) plot.clear();
    this.localization.clear();
    this.firstPoseAt = null;
    this.loopCounters = null;
    this.loopEdges = 0;
    $("#stat-loops").classList.add("hidden");
    $("#map-empty").innerHTML = "<strong>Waiting for the first map…</strong><span>The robot's map appears here as soon as the server sends it.</span>";
    $("#map-empty").classList.remove("hidden");
    if (session) this.updateSession(session);
    this.stream = new SessionStream(sessionId, {
      onState: (state) => this.showState(state),
      onMapFull: (message, cells) => {
        this.view.setMapFull(message, cells);
        $("#map-empty").classList.add("hidden");
        this.showMapMeta();
      },
      onMapDelta: (message, tiles) => {
        if (this.view.applyDelta(message, tiles)) this.showMapMeta();
      },
      onPose: (pose) => this.onPose(pose),
      onScene: (scene) => {
        this.view.setScene(scene);
        this.showLoops(scene.loops, null);
      },
      onStatus: (session) => this.updateSession(session),
      onError: (error) => this.dashboard.reportOnce(`stream-${sessionId}`, "Live stream problem", error.message),
    });
  }

  reconnect() {
    if (this.sessionId) this.open(this.sessionId);
  }

  showState(state) {
    if (state === "unauthorized") this.dashboard.askToken();
    const [label, kind] = STATE_LABELS[state] || [state, ""];
    const pill = $("#stream-state");
    pill.textContent = label;
    pill.className = `pill ${kind}`;
  }

  updateSession(session) {
    $("#map-title-name").textContent = session.robot_id;
    this.session = session;
    this.localization.updateSession(session);
    this.showMapMeta();
  }

  showMapMeta() {
    const meta = this.view.meta;
    const parts = [];
    if (this.session) parts.push(`${this.session.job_id ? "replay" : this.session.mode} · ${this.session.status}`);
    if (meta) {
      parts.push(`${(meta.width * meta.resolution).toFixed(1)} × ${(meta.height * meta.resolution).toFixed(1)} m`);
      parts.push(`${Math.round(meta.resolution * 100)} cm cells`);
      $("#map-version").textContent = String(meta.version ?? "—");
    }
    $("#map-title-meta").textContent = parts.join(" · ");
  }

  onPose(pose) {
    if (![pose.x, pose.y, pose.theta].every(Number.isFinite)) return;
    this.view.setPose(pose);
    const now = performance.now() / 1000;
    this.firstPoseAt ??= now;
    this.lastPoseAt = now;
    const t = now - this.firstPoseAt;
    const cov = pose.covariance || [];
    $("#pose-x").textContent = `${formatNumber(pose.x)} m`;
    $("#pose-y").textContent = `${formatNumber(pose.y)} m`;
    $("#pose-th").textContent = `${formatNumber((pose.theta * 180) / Math.PI, 1)}°`;
    const sxy = Math.sqrt(Math.max(0, (cov[0] ?? NaN) + (cov[4] ?? NaN)));
    $("#pose-sxy").textContent = Number.isFinite(sxy) ? `${(sxy * 100).toFixed(1)} cm` : "—";
    const sth = Math.sqrt(Math.max(0, cov[8] ?? NaN));
    $("#pose-sth").textContent = Number.isFinite(sth) ? `${((sth * 180) / Math.PI).toFixed(2)}°` : "—";

    this.plots.neff.push(t, { n_effective: pose.n_effective });
    $("#val-neff").textContent = formatNumber(pose.n_effective, 1);
    const latencyMs = pose.latency_s != null ? pose.latency_s * 1000 : null;
    const elapsedMs = pose.elapsed_s != null ? pose.elapsed_s * 1000 : null;
    this.plots.latency.push(t, { latency: latencyMs, elapsed: elapsedMs });
    $("#val-latency").textContent = formatMs(latencyMs ?? elapsedMs);
    this.plots.score.push(t, { match_score: pose.match_score });
    $("#val-score").textContent = formatNumber(pose.match_score, 2);
    this.pushWeights(t, pose.sensor_weights || {});
    this.localization.onPose(pose, t);
    if (pose.loop_closure) this.showLoops(null, pose.loop_closure);
    const degree = degradationDegree(pose);
    if (Number.isFinite(degree)) {
      $("#card-degradation").classList.remove("hidden");
      this.plots.degradation.push(t, { degree });
      $("#val-degradation").textContent = `${degree.toFixed(2)}${degree >= 0.5 ? " · corridor" : ""}`;
    }
  }

  // Loop-closure read-out: edges on the map from scene messages, counters from pose messages
  // (only filter updates carry them; the card stays hidden for sessions without loop closure).
  showLoops(loops, counters) {
    if (counters) this.loopCounters = counters;
    if (Array.isArray(loops)) this.loopEdges = loops.length;
    if (!this.loopCounters && !this.loopEdges) return;
    $("#stat-loops").classList.remove("hidden");
    const closures = this.loopCounters?.closures ?? this.loopEdges;
    const corrections = this.loopCounters?.corrections;
    $("#loop-closures").textContent = String(closures ?? "—");
    $("#loop-corrections").textContent = corrections == null ? "—" : String(corrections);
  }

  pushWeights(t, weights) {
    const plot = this.plots.weights;
    let added = false;
    for (const key of Object.keys(weights)) {
      added = plot.addSeries({ key, color: SERIES_COLORS[plot.options.series.length % SERIES_COLORS.length], label: key }) || added;
    }
    if (added) {
      $("#legend-weights").innerHTML = plot.options.series
        .map((s) => `<span><i style="background:${s.color}"></i>${s.label.replace(/[<>&]/g, "")}</span>`)
        .join("");
    }
    plot.push(t, weights);
  }

  showPoseAge() {
    if (!this.lastPoseAt) {
      $("#pose-age").textContent = "";
      return;
    }
    const age = performance.now() / 1000 - this.lastPoseAt;
    $("#pose-age").textContent = age < 2 ? "just now" : `${Math.round(age)} s ago`;
  }

  showCursor(x, y, cell) {
    const chip = $("#cursor-pos");
    if (x == null) {
      chip.classList.add("hidden");
      return;
    }
    chip.classList.remove("hidden");
    const state = cell == null ? "" : cell < 0 ? " · unknown" : cell >= 65 ? " · occupied" : cell <= 25 ? " · free" : ` · ${cell} %`;
    chip.textContent = `x ${x.toFixed(2)} m   y ${y.toFixed(2)} m${state}`;
  }

  showScale(scale) {
    const { metres, pixels } = niceScaleBar(scale);
    const chip = $("#scale-bar-label");
    chip.classList.remove("hidden");
    chip.innerHTML = `<span style="display:inline-block;width:${pixels.toFixed(0)}px;height:6px;border:1.5px solid #1b2733;border-top:0;vertical-align:middle;margin-right:8px"></span>${metres} m`;
  }

  async saveMap() {
    const name = $("#save-map-name").value.trim();
    if (!this.sessionId) {
      toast("No robot selected", "Choose a robot whose map you want to save.", "error");
      return;
    }
    const button = $("#save-map-button");
    button.disabled = true;
    try {
      const saved = await api("maps", { method: "POST", json: { session_id: this.sessionId, name } });
      toast("Map saved", `${saved.name}: ${saved.width} × ${saved.height} cells`, "ok");
      $("#save-map-name").value = "";
      this.dashboard.maps.refresh();
    } catch (error) {
      toast("Could not save the map", error.message, "error");
    } finally {
      button.disabled = false;
    }
  }
}
