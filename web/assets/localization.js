// Localization in the live view (issue 14): the localization score plot with its alarm, the
// "Continue in localization" hand-over of a mapping session, and RViz's "2D Pose Estimate"
// (press = position, drag = heading, release = POST /sessions/{id}/initial_pose).

import { api } from "./api.js";
import { SERIES_COLORS, TimeSeriesPlot } from "./plots.js";
import { $, formatNumber, toast } from "./ui.js";

/** LocalizationConfig.score_alarm's default: the score below which the alarm counts. */
export const SCORE_ALARM = 0.5;
const ALARM_BAND = "rgba(190, 18, 60, 0.10)";
const ARROW_COLOR = "#16a34a";
const MIN_DRAG_PX = 4; // a press without a drag keeps the current heading

export class LocalizationTools {
  constructor(live) {
    this.live = live;
    this.session = null;
    this.estimate = null; // {x, y, theta} while the pose-estimate drag is on
    this.mode = false;
    this.plot = new TimeSeriesPlot($("#plot-locscore"), {
      series: [{ key: "score", color: SERIES_COLORS[0], label: "localizationScore" }],
      min: 0,
      max: 1,
      fill: true,
      bands: (value) => (value < SCORE_ALARM ? ALARM_BAND : null),
    });
    live.view.extraLayers.push((view, context) => this.drawEstimate(view, context));
    $("#pose-estimate").addEventListener("click", () => this.setMode(!this.mode));
    $("#localize-button").addEventListener("click", () => this.handOver());
  }

  // ---- session and pose hooks (live.js) ----

  clear() {
    this.plot.clear();
    this.setMode(false);
    $("#card-locscore").classList.add("hidden");
    $("#localize-result").textContent = "";
  }

  updateSession(session) {
    this.session = session;
    const localizing = session.mode === "localization";
    $("#card-locscore").classList.toggle("hidden", !localizing);
    $("#pose-estimate").classList.toggle("hidden", !localizing);
    $("#localize-button").classList.toggle("hidden", session.mode !== "mapping" || !!session.job_id);
    if (!localizing) this.setMode(false);
    this.showAlarm(this.latest);
  }

  onPose(pose, t) {
    const score = pose.localizationScore;
    if (score == null || !Number.isFinite(score)) return;
    $("#card-locscore").classList.remove("hidden");
    this.latest = pose;
    this.plot.push(t, { score });
    this.showAlarm(pose);
  }

  /** Red below the alarm setting or while the server reports a `localization` warning. */
  showAlarm(pose) {
    const label = $("#val-locscore");
    if (!pose) {
      label.textContent = "—";
      return;
    }
    const warning = this.session?.warnings?.localization;
    const alarm = pose.localizationScore < SCORE_ALARM || !!warning;
    const initialized = pose.positionInitialized ? "" : " · not initialized";
    label.textContent = `${formatNumber(pose.localizationScore, 2)}${initialized}`;
    label.classList.toggle("alarm", alarm);
    label.title = warning || (alarm ? `below the alarm setting ${SCORE_ALARM}` : "");
  }

  // ---- "Continue in localization" ----

  async handOver() {
    const sessionId = this.live.sessionId;
    const name = $("#save-map-name").value.trim();
    const result = $("#localize-result");
    if (!sessionId) return;
    if (!name) {
      result.textContent = "Enter the name to save the map under first.";
      $("#save-map-name").focus();
      return;
    }
    const button = $("#localize-button");
    button.disabled = true;
    result.textContent = "Saving the map and switching…";
    try {
      const session = await api(`sessions/${sessionId}/localize`, {
        method: "POST",
        json: { map_name: name },
      });
      toast("Continuing in localization", `Map ${name} saved; the robot localizes on it.`, "ok");
      $("#save-map-name").value = "";
      this.live.dashboard.maps.refresh();
      await this.live.dashboard.refreshSessions();
      this.live.reconnect(); // same id, new engine: the old stream ended
      result.textContent = `Localizing on ${name} (map ${session.map_id}).`;
    } catch (error) {
      result.textContent = error.message;
      toast("Could not continue in localization", error.message, "error");
    } finally {
      button.disabled = false;
    }
  }

  // ---- "2D Pose Estimate" ----

  setMode(on) {
    this.mode = on;
    this.estimate = null;
    this.live.view.pointerTool = on ? this : null;
    const button = $("#pose-estimate");
    button.setAttribute("aria-pressed", String(on));
    button.classList.toggle("primary", on);
    this.live.view.base.classList.toggle("pose-estimate", on);
    this.live.view.overlayDirty = true;
  }

  // MapView pointer tool: world coordinates of press, move and release.
  pointerDown(x, y) {
    this.estimate = { x, y, theta: this.live.view.pose?.theta ?? 0, dragged: false };
    this.live.view.overlayDirty = true;
  }

  pointerMove(x, y) {
    const estimate = this.estimate;
    if (!estimate) return;
    const dx = x - estimate.x;
    const dy = y - estimate.y;
    if (Math.hypot(dx, dy) * this.live.view.scale >= MIN_DRAG_PX) {
      estimate.theta = Math.atan2(dy, dx);
      estimate.dragged = true;
    }
    this.live.view.overlayDirty = true;
  }

  pointerUp(x, y) {
    if (!this.estimate) return;
    this.pointerMove(x, y);
    const { x: px, y: py, theta } = this.estimate;
    this.setMode(false);
    this.sendInitialPose(px, py, theta);
  }

  async sendInitialPose(x, y, theta) {
    const sessionId = this.live.sessionId;
    try {
      await api(`sessions/${sessionId}/initial_pose`, { method: "POST", json: { x, y, theta } });
      const degrees = ((theta * 180) / Math.PI).toFixed(0);
      toast("Initial pose set", `x ${x.toFixed(2)} m, y ${y.toFixed(2)} m, ${degrees}°`, "ok");
    } catch (error) {
      toast("Could not set the initial pose", error.message, "error");
    }
  }

  drawEstimate(view, context) {
    const estimate = this.estimate;
    if (!estimate) return;
    const [sx, sy] = view.worldToScreen(estimate.x, estimate.y);
    const length = 42;
    // Screen y points down, so the heading's sine flips.
    const ex = sx + length * Math.cos(estimate.theta);
    const ey = sy - length * Math.sin(estimate.theta);
    const head = 10;
    const back = Math.atan2(sy - ey, ex - sx);
    context.save();
    context.strokeStyle = ARROW_COLOR;
    context.fillStyle = ARROW_COLOR;
    context.lineWidth = 3;
    context.beginPath();
    context.arc(sx, sy, 4, 0, 2 * Math.PI);
    context.fill();
    context.beginPath();
    context.moveTo(sx, sy);
    context.lineTo(ex, ey);
    context.stroke();
    context.beginPath();
    context.moveTo(ex, ey);
    context.lineTo(ex - head * Math.cos(back - 0.45), ey + head * Math.sin(back - 0.45));
    context.lineTo(ex - head * Math.cos(back + 0.45), ey + head * Math.sin(back + 0.45));
    context.closePath();
    context.fill();
    context.restore();
  }
}
