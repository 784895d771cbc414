// Small live time-series plots on canvas: a rolling window of samples per series, light grid,
// min/max labels and the latest value. Redrawn at most a few times per second.

const WINDOW_S = 60;
const MAX_SAMPLES = 1200;
const REDRAW_MS = 200;
const MIN_SPAN_S = 10;

export class TimeSeriesPlot {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {object} options  series: [{key, color, label}], min, max (fixed axis bounds or
   *                          undefined for auto), unit (for labels), fill (area under the first
   *                          series), bands: function(value) -> colour or null for shading
   */
  constructor(canvas, options) {
    this.canvas = canvas;
    this.options = options;
    this.samples = new Map(options.series.map((s) => [s.key, []]));
    this.lastDraw = 0;
    this.pending = false;
  }

  push(time, values) {
    for (const series of this.options.series) {
      const value = values[series.key];
      if (value == null || !Number.isFinite(value)) continue;
      const list = this.samples.get(series.key);
      list.push([time, value]);
      if (list.length > MAX_SAMPLES) list.splice(0, list.length - MAX_SAMPLES);
    }
    this.schedule();
  }

  addSeries(series) {
    if (this.samples.has(series.key)) return false;
    this.options.series.push(series);
    this.samples.set(series.key, []);
    return true;
  }

  clear() {
    for (const list of this.samples.values()) list.length = 0;
    this.schedule();
  }

  schedule() {
    if (this.pending) return;
    this.pending = true;
    const wait = Math.max(0, REDRAW_MS - (performance.now() - this.lastDraw));
    setTimeout(() => {
      this.pending = false;
      this.lastDraw = performance.now();
      requestAnimationFrame(() => this.draw());
    }, wait);
  }

  draw() {
    const canvas = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (!w || !h) return;
    if (canvas.width !== Math.round(w * dpr)) canvas.width = Math.round(w * dpr);
    if (canvas.height !== Math.round(h * dpr)) canvas.height = Math.round(h * dpr);
    const context = canvas.getContext("2d");
    context.setTransform(dpr, 0, 0, dpr, 0, 0);
    context.clearRect(0, 0, w, h);

    let tMax = -Infinity;
    let tFirst = Infinity;
    let lo = Infinity;
    let hi = -Infinity;
    for (const list of this.samples.values()) {
      if (!list.length) continue;
      tMax = Math.max(tMax, list[list.length - 1][0]);
      tFirst = Math.min(tFirst, list[0][0]);
    }
    // The window grows from the first sample to WINDOW_S, then scrolls.
    const span = Math.min(WINDOW_S, Math.max(MIN_SPAN_S, tMax - tFirst));
    const tMin = tMax - span;
    for (const list of this.samples.values()) {
      for (const [t, v] of list) {
        if (t < tMin) continue;
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
    const { min, max, unit = "" } = this.options;
    if (min !== undefined) lo = min;
    if (max !== undefined) hi = Math.max(max, min !== undefined && hi > max ? hi : max);
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) {
      context.fillStyle = "#8d99a8";
      context.font = "12px system-ui, sans-serif";
      context.fillText("waiting for data…", 8, h / 2 + 4);
      return;
    }
    if (hi - lo < 1e-9) {
      hi += 1;
      lo = min !== undefined ? lo : lo - 1;
    }
    const padLeft = 48;
    const padTop = 6;
    const padBottom = 6;
    const plotW = w - padLeft - 4;
    const plotH = h - padTop - padBottom;
    const xOf = (t) => padLeft + ((t - tMin) / span) * plotW;
    const yOf = (v) => padTop + (1 - (v - lo) / (hi - lo)) * plotH;

    context.font = "10.5px system-ui, sans-serif";
    context.textAlign = "right";
    for (let i = 0; i <= 2; i++) {
      const value = lo + ((hi - lo) * i) / 2;
      const y = Math.round(yOf(value)) + 0.5;
      context.strokeStyle = i === 0 ? "#d5dce4" : "#edf1f5";
      context.beginPath();
      context.moveTo(padLeft, y);
      context.lineTo(w - 4, y);
      context.stroke();
      context.fillStyle = "#8d99a8";
      context.fillText(formatTick(value, unit), padLeft - 5, y + 3.5);
    }
    context.textAlign = "left";

    const bands = this.options.bands;
    this.options.series.forEach((series, index) => {
      const list = this.samples.get(series.key).filter(([t]) => t >= tMin);
      if (!list.length) return;
      if (bands && index === 0) {
        for (let i = 1; i < list.length; i++) {
          const colour = bands(list[i][1]);
          if (!colour) continue;
          context.fillStyle = colour;
          context.fillRect(xOf(list[i - 1][0]), padTop, xOf(list[i][0]) - xOf(list[i - 1][0]) + 0.5, plotH);
        }
      }
      context.beginPath();
      list.forEach(([t, v], i) => (i ? context.lineTo(xOf(t), yOf(v)) : context.moveTo(xOf(t), yOf(v))));
      if (this.options.fill && index === 0) {
        context.save();
        context.lineTo(xOf(list[list.length - 1][0]), yOf(lo));
        context.lineTo(xOf(list[0][0]), yOf(lo));
        context.closePath();
        context.fillStyle = hexAlpha(series.color, 0.12);
        context.fill();
        context.restore();
        context.beginPath();
        list.forEach(([t, v], i) => (i ? context.lineTo(xOf(t), yOf(v)) : context.moveTo(xOf(t), yOf(v))));
      }
      context.strokeStyle = series.color;
      context.lineWidth = 1.6;
      context.lineJoin = "round";
      context.stroke();
      const [lt, lv] = list[list.length - 1];
      context.fillStyle = series.color;
      context.beginPath();
      context.arc(xOf(lt), yOf(lv), 2.5, 0, 2 * Math.PI);
      context.fill();
    });
  }
}

function formatTick(value, unit) {
  if (unit === " ms" && Math.abs(value) >= 1000) return `${(value / 1000).toFixed(1)} s`;
  const abs = Math.abs(value);
  const digits = abs >= 10 || abs === 0 ? 0 : abs >= 1 ? 1 : 2;
  const text = value.toFixed(digits);
  return `${text}${unit}`;
}

function hexAlpha(hex, alpha) {
  const value = parseInt(hex.slice(1), 16);
  return `rgba(${(value >> 16) & 255}, ${(value >> 8) & 255}, ${value & 255}, ${alpha})`;
}

export const SERIES_COLORS = ["#0e7490", "#7c3aed", "#d97706", "#15803d", "#be123c", "#475569"];
