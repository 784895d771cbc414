// Replay panel: pick or upload a log, start a job, follow its progress, show its metrics.

import { api } from "./api.js";
import { $, formatBytes, formatDuration, formatNumber, toast } from "./ui.js";

const POLL_MS = 1000;
const FINISHED = new Set(["done", "failed", "cancelled", "interrupted"]);

export class ReplayPanel {
  constructor(dashboard) {
    this.dashboard = dashboard;
    this.job = null;
    $("#replay-form").addEventListener("submit", (event) => {
      event.preventDefault();
      this.startJob();
    });
    $("#job-cancel").addEventListener("click", () => this.cancel());
    $("#job-watch").addEventListener("click", () => {
      if (!this.job?.session_id) return;
      this.dashboard.showView("live");
      this.dashboard.select(this.job.session_id);
    });
  }

  start() {
    this.loadLogs();
    this.poll();
  }

  async loadLogs() {
    const select = $("#replay-log");
    try {
      const body = await api("logs");
      // Ground-truth files (TUM trajectories, relations) are offered for the truth field only.
      const isTruth = (log) => log.kind === "ground_truth" || /(\.tum|relations)$/i.test(log.name);
      const all = body.logs || [];
      const logs = all.filter((log) => !isTruth(log));
      select.replaceChildren();
      const none = new Option(logs.length ? "Choose a log…" : "No logs in the data folder", "");
      select.append(none);
      for (const log of logs) select.append(new Option(`${log.name}  (${formatBytes(log.size)})`, log.name));
      const truths = all.filter(isTruth).map((log) => log.name);
      $("#replay-truth-options").replaceChildren(...truths.map((name) => new Option(name, name)));
    } catch (error) {
      select.replaceChildren(new Option("Logs unavailable", ""));
      toast("Cannot list logs", error.message, "error");
    }
  }

  async startJob() {
    const file = $("#replay-upload").files[0];
    const log = $("#replay-log").value;
    if (!file && !log) {
      toast("Choose a log", "Pick a log from the data folder or upload one.", "error");
      return;
    }
    let config = {};
    const text = $("#replay-config").value.trim();
    if (text) {
      try {
        config = JSON.parse(text);
      } catch (error) {
        toast("Config is not valid JSON", error.message, "error");
        return;
      }
    }
    const particles = Number($("#replay-particles").value);
    if (Number.isInteger(particles) && particles > 0) {
      config.filter = { ...(config.filter || {}), particles };
    }
    const speedValue = $("#replay-speed").value;
    const speed = ["max", "realtime"].includes(speedValue) ? speedValue : Number(speedValue);
    const options = { config, speed };
    const maxScans = Number($("#replay-max-scans").value);
    if ($("#replay-max-scans").value && Number.isInteger(maxScans) && maxScans > 0) options.max_scans = maxScans;
    const button = $("#replay-start");
    button.disabled = true;
    try {
      let job;
      if (file) {
        const form = new FormData();
        form.append("file", file);
        form.append("options", JSON.stringify(options));
        job = await api("jobs/upload", { method: "POST", form });
        $("#replay-upload").value = "";
      } else {
        const truth = $("#replay-truth").value.trim();
        if (truth) {
          options.ground_truth = truth;
          options.relations_offset = Number($("#replay-offset").value) || 0;
        }
        job = await api("jobs", { method: "POST", json: { log, ...options } });
      }
      this.job = job;
      this.showJob(job);
      toast("Replay started", job.log, "ok");
      this.poll();
    } catch (error) {
      toast("Could not start the replay", error.message, "error");
    } finally {
      button.disabled = false;
    }
  }

  async cancel() {
    if (!this.job) return;
    try {
      this.showJob(await api(`jobs/${encodeURIComponent(this.job.id)}/cancel`, { method: "POST" }));
    } catch (error) {
      toast("Could not cancel", error.message, "error");
    }
  }

  async poll() {
    clearTimeout(this.timer);
    try {
      const body = await api("jobs");
      const jobs = body.jobs || [];
      this.renderJobs(jobs);
      $("#server-jobs").textContent = String(jobs.filter((j) => !FINISHED.has(j.status)).length);
      const current = this.job ? jobs.find((j) => j.id === this.job.id) : jobs.find((j) => !FINISHED.has(j.status));
      if (current) this.showJob(current);
    } catch (error) {
      if (error.status !== 401) this.dashboard.reportOnce("jobs", "Cannot list jobs", error.message);
    }
    const active = this.job && !FINISHED.has(this.job.status);
    this.timer = setTimeout(() => this.poll(), active ? POLL_MS : POLL_MS * 4);
  }

  showJob(job) {
    this.job = job;
    const percent = Math.max(0, Math.min(100, job.progress ?? 0));
    $("#job-title").textContent = `Replay · ${job.log}`;
    $("#job-progress").style.width = `${percent}%`;
    $("#job-percent").textContent = `${percent.toFixed(percent >= 100 ? 0 : 1)} %`;
    $("#job-status").textContent = `${job.status}${job.scans_total ? ` · ${job.scans_done} / ${job.scans_total} scans` : ""}`;
    $("#job-rate").textContent = formatNumber(job.scans_per_s, 1);
    $("#job-eta").textContent = FINISHED.has(job.status) ? "—" : formatDuration(job.eta_s);
    $("#job-cancel").disabled = FINISHED.has(job.status);
    $("#job-watch").disabled = !job.session_id || FINISHED.has(job.status);
    $("#job-card").dataset.status = job.status;
    if (job.status === "failed" && job.error) $("#job-status").textContent = `failed: ${job.error}`;
    this.showMetrics(job);
  }

  showMetrics(job) {
    const card = $("#metrics-card");
    const metrics = job.result?.metrics;
    if (job.status !== "done") {
      card.classList.add("hidden");
      return;
    }
    card.classList.remove("hidden");
    const body = $("#metrics-table tbody");
    body.replaceChildren();
    const rows = metrics ? flatten(metrics) : [];
    $("#metrics-note").textContent = metrics ? "" : "no ground truth given";
    if (!rows.length) {
      const row = body.insertRow();
      const cell = row.insertCell();
      cell.colSpan = 2;
      cell.className = "muted";
      cell.textContent = "This log had no ground truth, so there are no accuracy metrics.";
    }
    for (const [key, value] of rows) {
      const [label, unit] = metricLabel(key);
      const row = body.insertRow();
      row.insertCell().textContent = label;
      const cell = row.insertCell();
      cell.className = "num";
      const text = typeof value === "number" ? `${formatMetric(value)}${unit}` : String(value);
      cell.textContent = key === "metric" ? text.toUpperCase() : text;
    }
    if (job.result?.map_id) {
      const row = body.insertRow();
      row.insertCell().textContent = "Saved map";
      const cell = row.insertCell();
      cell.className = "num";
      const link = document.createElement("a");
      link.href = "#view=maps";
      link.textContent = "open in Maps";
      link.addEventListener("click", (event) => {
        event.preventDefault();
        this.dashboard.showView("maps");
      });
      cell.append(link);
    }
  }

  renderJobs(jobs) {
    const body = $("#jobs-table tbody");
    body.replaceChildren();
    if (!jobs.length) {
      const row = body.insertRow();
      const cell = row.insertCell();
      cell.colSpan = 3;
      cell.className = "muted";
      cell.textContent = "No replays yet.";
      return;
    }
    for (const job of jobs.slice(0, 8)) {
      const row = body.insertRow();
      row.className = "clickable";
      row.addEventListener("click", () => this.showJob(job));
      row.insertCell().textContent = job.log;
      row.insertCell().textContent = job.status;
      const cell = row.insertCell();
      cell.className = "num";
      cell.textContent = `${(job.progress ?? 0).toFixed(0)} %`;
    }
  }
}

function flatten(object, prefix = "") {
  const rows = [];
  for (const [key, value] of Object.entries(object)) {
    const name = prefix ? `${prefix}.${key}` : key;
    if (value && typeof value === "object" && !Array.isArray(value)) rows.push(...flatten(value, name));
    else if (value != null && !Array.isArray(value)) rows.push([name, value]);
  }
  return rows;
}

const UNIT_SUFFIXES = [
  ["_deg", "°"],
  ["_rad", " rad"],
  ["_m", " m"],
  ["_s", " s"],
];
const LABELS = { metric: ["Evaluation", ""], n_matched: ["Poses matched", ""] };
const WORDS = { ate: "ATE", rpe: "RPE", rmse: "RMSE", trans: "translation", rot: "rotation", n: "number of" };

/** "trans_rmse_m" -> ["Translation RMSE", " m"]; nested keys keep their parent as a prefix. */
function metricLabel(key) {
  if (LABELS[key]) return LABELS[key];
  let unit = "";
  let name = key;
  for (const [suffix, text] of UNIT_SUFFIXES) {
    if (name.endsWith(suffix)) {
      unit = text;
      name = name.slice(0, -suffix.length);
      break;
    }
  }
  const words = name.split(/[._]/).filter(Boolean).map((word) => WORDS[word] ?? word);
  const text = words.join(" ");
  return [text.charAt(0).toUpperCase() + text.slice(1), unit];
}

function formatMetric(value) {
  if (Number.isInteger(value)) return String(value);
  const abs = Math.abs(value);
  return abs >= 100 ? value.toFixed(1) : abs >= 1 ? value.toFixed(3) : value.toPrecision(3);
}
