// Live occupancy-grid view: a cell-per-pixel offscreen canvas holds the grid (updated only from
// map_full / map_delta), and two stacked screen canvases draw it: the base layer (grid blit,
// metric grid) redraws only when the view or the map changes; the overlay layer (pose, covariance,
// trail, loop closures, scan, particles) redraws per pose. Nothing decodes or repaints the whole grid per pose.

import { MAP_COLORS, knownBounds, paintCells, unionBounds } from "./gridimage.js";
import { OVERLAY_COLORS, drawLoops, drawParticles, drawPoints, drawPose, drawTrail } from "./overlay.js";

const GRID_COLORS = {
  line: "rgba(90, 110, 130, 0.16)",
  major: "rgba(90, 110, 130, 0.30)",
  label: "rgba(70, 85, 100, 0.75)",
};
const NICE_STEPS = [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500];

export class MapView {
  constructor(wrap, baseCanvas, overlayCanvas, { onCursor, onViewChange } = {}) {
    this.wrap = wrap;
    this.base = baseCanvas;
    this.overlay = overlayCanvas;
    this.onCursor = onCursor || (() => {});
    this.onViewChange = onViewChange || (() => {});
    this.meta = null; // {width, height, resolution, origin:[x,y], version}
    this.cells = null; // Int8Array copy of the grid, for cursor read-out
    this.known = null; // bounds of the explored cells, for fitting the view
    this.offscreen = document.createElement("canvas");
    this.scale = 20; // screen px per metre
    this.center = [0, 0];
    this.layers = { scan: true, trail: true, loops: true, particles: false, grid: true };
    this.follow = false;
    this.autoFit = true; // keep the growing map fitted until the user pans or zooms
    this.pose = null;
    this.scene = null;
    this.extraLayers = []; // (view, context) => void, drawn over the overlay (e.g. orders.js)
    this.pointerTool = null; // {pointerDown, pointerMove, pointerUp}(x, y) in metres, instead of panning
    this.trailTail = []; // poses since the last scene message: [x, y, degraded]
    this.degradedSpans = []; // [x, y, degraded] history from pose messages
    this.baseDirty = true;
    this.overlayDirty = true;
    // Counters for tests and the benchmark: frames drawn per layer and time spent drawing (ms).
    // loopsDrawn: loop-closure edges in the last overlay frame (0 when the layer is off).
    this.stats = { baseFrames: 0, overlayFrames: 0, baseMs: 0, overlayMs: 0, poses: 0, markerScreen: null, loopsDrawn: 0 };
    this.resize();
    new ResizeObserver(() => this.resize()).observe(wrap);
    this.installInput();
    const loop = () => {
      this.render();
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  // ---- data ----

  reset() {
    this.meta = null;
    this.known = null;
    this.autoFit = true;
    this.cells = null;
    this.pose = null;
    this.scene = null;
    this.trailTail = [];
    this.degradedSpans = [];
    this.baseDirty = this.overlayDirty = true;
  }

  setMapFull(message, cells) {
    const { width, height, resolution, origin } = message;
    if (cells.length !== width * height) throw new Error("map_full: cell count does not match size");
    const first = !this.meta || this.autoFit;
    this.meta = { width, height, resolution, origin: [origin[0], origin[1]], version: message.version };
    this.cells = cells;
    this.known = knownBounds(cells, width, height);
    this.offscreen.width = width;
    this.offscreen.height = height;
    const context = this.offscreen.getContext("2d");
    const image = context.createImageData(width, height);
    paintCells(cells, width, height, new Uint32Array(image.data.buffer));
    context.putImageData(image, 0, 0);
    if (first) this.fit();
    this.baseDirty = true;
  }

  applyDelta(message, tiles) {
    const meta = this.meta;
    if (!meta || message.width !== meta.width || message.height !== meta.height) return false;
    const context = this.offscreen.getContext("2d");
    for (const tile of tiles) {
      const { col, row, width, height, cells } = tile;
      if (cells.length !== width * height) continue;
      const image = context.createImageData(width, height);
      paintCells(cells, width, height, new Uint32Array(image.data.buffer));
      context.putImageData(image, col, meta.height - row - height);
      const inTile = knownBounds(cells, width, height);
      if (inTile) {
        const bounds = [col + inTile[0], row + inTile[1], col + inTile[2], row + inTile[3]];
        this.known = unionBounds(this.known, bounds);
      }
      for (let r = 0; r < height; r++) {
        this.cells.set(cells.subarray(r * width, (r + 1) * width), (row + r) * meta.width + col);
      }
    }
    meta.version = message.version;
    this.baseDirty = true;
    if (this.autoFit) this.fitIfOutgrown();
    return true;
  }

  setPose(pose) {
    if (![pose.x, pose.y, pose.theta].every(Number.isFinite)) return;
    this.pose = pose;
    this.stats.poses += 1;
    const degraded = degradationDegree(pose) >= 0.5;
    this.trailTail.push([pose.x, pose.y, degraded]);
    if (this.trailTail.length > 2000) this.trailTail.shift();
    this.degradedSpans.push([pose.x, pose.y, degraded]);
    if (this.degradedSpans.length > 20000) this.degradedSpans.shift();
    if (this.follow) this.keepInView(pose.x, pose.y);
    this.overlayDirty = true;
  }

  setScene(scene) {
    this.scene = scene;
    this.trailTail = [];
    this.overlayDirty = true;
  }

  setLayer(name, on) {
    this.layers[name] = on;
    if (name === "grid") this.baseDirty = true;
    this.overlayDirty = true;
  }

  // ---- view ----

  resize() {
    const dpr = window.devicePixelRatio || 1;
    const { clientWidth: w, clientHeight: h } = this.wrap;
    for (const canvas of [this.base, this.overlay]) {
      canvas.width = Math.max(1, Math.round(w * dpr));
      canvas.height = Math.max(1, Math.round(h * dpr));
    }
    this.cssSize = [w, h];
    this.dpr = dpr;
    this.baseDirty = this.overlayDirty = true;
    if (this.needsFit && w > 1 && h > 1) this.fit();
  }

  fit() {
    if (!this.meta) return;
    if (this.cssSize[0] < 2 || this.cssSize[1] < 2) {
      this.needsFit = true; // hidden: fit once the view has a size again
      return;
    }
    this.needsFit = false;
    // Fit the explored part of the grid (the engine pads the map with unknown margins).
    const { width, height, resolution, origin } = this.meta;
    const [colMin, rowMin, colMax, rowMax] = this.known ?? [0, 0, width - 1, height - 1];
    const [w, h] = this.cssSize;
    const extentX = Math.max(2, (colMax - colMin + 1) * resolution);
    const extentY = Math.max(2, (rowMax - rowMin + 1) * resolution);
    this.scale = Math.max(0.5, Math.min((w - 60) / extentX, (h - 90) / extentY, 200));
    this.center = [
      origin[0] + colMin * resolution + extentX / 2,
      origin[1] + rowMin * resolution + extentY / 2,
    ];
    this.viewChanged();
  }

  /** While auto-fitting, refit when the explored area reaches the edge of the view. */
  fitIfOutgrown() {
    if (!this.known || !this.meta) return;
    const { resolution, origin } = this.meta;
    const [colMin, rowMin, colMax, rowMax] = this.known;
    const [left, bottom] = this.worldToScreen(origin[0] + colMin * resolution, origin[1] + rowMin * resolution);
    const [right, top] = this.worldToScreen(origin[0] + (colMax + 1) * resolution, origin[1] + (rowMax + 1) * resolution);
    const [w, h] = this.cssSize;
    if (left < 10 || top < 10 || right > w - 10 || bottom > h - 40) this.fit();
  }

  keepInView(x, y) {
    const [sx, sy] = this.worldToScreen(x, y);
    const [w, h] = this.cssSize;
    if (sx < w * 0.25 || sx > w * 0.75 || sy < h * 0.25 || sy > h * 0.75) {
      this.center = [x, y];
      this.viewChanged();
    }
  }

  viewChanged() {
    this.baseDirty = this.overlayDirty = true;
    this.onViewChange(this.scale);
  }

  worldToScreen(x, y) {
    const [w, h] = this.cssSize;
    return [w / 2 + (x - this.center[0]) * this.scale, h / 2 - (y - this.center[1]) * this.scale];
  }

  screenToWorld(sx, sy) {
    const [w, h] = this.cssSize;
    return [this.center[0] + (sx - w / 2) / this.scale, this.center[1] - (sy - h / 2) / this.scale];
  }

  /** ROS value (-1..100) of the cell under a world point, or null outside the grid. */
  cellAt(x, y) {
    const meta = this.meta;
    if (!meta) return null;
    const col = Math.floor((x - meta.origin[0]) / meta.resolution);
    const row = Math.floor((y - meta.origin[1]) / meta.resolution);
    if (col < 0 || row < 0 || col >= meta.width || row >= meta.height) return null;
    return this.cells[row * meta.width + col];
  }

  installInput() {
    let drag = null;
    const canvas = this.base;
    const world = (event) => {
      const rect = canvas.getBoundingClientRect();
      return this.screenToWorld(event.clientX - rect.left, event.clientY - rect.top);
    };
    let tool = null; // the pointer tool that owns this press (localization.js's pose estimate)
    canvas.addEventListener("pointerdown", (event) => {
      if (this.pointerTool) {
        tool = this.pointerTool;
        canvas.setPointerCapture(event.pointerId);
        tool.pointerDown(...world(event));
        return;
      }
      this.autoFit = false;
      drag = { x: event.clientX, y: event.clientY, center: [...this.center] };
      canvas.setPointerCapture(event.pointerId);
      canvas.classList.add("dragging");
    });
    canvas.addEventListener("pointerup", (event) => {
      if (tool) {
        canvas.releasePointerCapture(event.pointerId);
        tool.pointerUp(...world(event));
        tool = null;
        return;
      }
      drag = null;
      canvas.releasePointerCapture(event.pointerId);
      canvas.classList.remove("dragging");
    });
    canvas.addEventListener("pointermove", (event) => {
      const rect = canvas.getBoundingClientRect();
      if (tool) tool.pointerMove(...world(event));
      if (drag) {
        this.center = [
          drag.center[0] - (event.clientX - drag.x) / this.scale,
          drag.center[1] + (event.clientY - drag.y) / this.scale,
        ];
        this.viewChanged();
      }
      const [x, y] = this.screenToWorld(event.clientX - rect.left, event.clientY - rect.top);
      this.onCursor(x, y, this.cellAt(x, y));
    });
    canvas.addEventListener("pointerleave", () => this.onCursor(null));
    canvas.addEventListener(
      "wheel",
      (event) => {
        event.preventDefault();
        this.autoFit = false;
        const rect = canvas.getBoundingClientRect();
        const sx = event.clientX - rect.left;
        const sy = event.clientY - rect.top;
        const [wx, wy] = this.screenToWorld(sx, sy);
        const factor = Math.exp(-event.deltaY * 0.0015);
        this.scale = Math.min(400, Math.max(0.5, this.scale * factor));
        // Keep the world point under the cursor fixed while zooming.
        const [nx, ny] = this.screenToWorld(sx, sy);
        this.center = [this.center[0] + wx - nx, this.center[1] + wy - ny];
        this.viewChanged();
      },
      { passive: false },
    );
  }

  // ---- drawing ----

  render() {
    if (this.baseDirty) {
      this.baseDirty = false;
      const started = performance.now();
      this.drawBase();
      this.stats.baseMs += performance.now() - started;
    }
    if (this.overlayDirty) {
      this.overlayDirty = false;
      const started = performance.now();
      this.drawOverlay();
      this.stats.overlayMs += performance.now() - started;
    }
  }

  drawBase() {
    const context = this.base.getContext("2d");
    const [w, h] = this.cssSize;
    context.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    context.fillStyle = `rgb(${MAP_COLORS.outside.join(",")})`;
    context.fillRect(0, 0, w, h);
    this.stats.baseFrames += 1;
    if (!this.meta) return;
    const { width, height, resolution, origin } = this.meta;
    const [left, top] = this.worldToScreen(origin[0], origin[1] + height * resolution);
    const pixelsPerCell = resolution * this.scale;
    context.imageSmoothingEnabled = pixelsPerCell < 1;
    context.drawImage(this.offscreen, left, top, width * pixelsPerCell, height * pixelsPerCell);
    if (this.layers.grid) this.drawMetricGrid(context, w, h);
  }

  gridStep() {
    return NICE_STEPS.find((step) => step * this.scale >= 56) ?? NICE_STEPS[NICE_STEPS.length - 1];
  }

  drawMetricGrid(context, w, h) {
    const step = this.gridStep();
    const [x0, y1] = this.screenToWorld(0, 0);
    const [x1, y0] = this.screenToWorld(w, h);
    context.lineWidth = 1;
    context.font = "11px system-ui, sans-serif";
    context.fillStyle = GRID_COLORS.label;
    const major = step * 5;
    const isMajor = (value) => Math.abs(value / major - Math.round(value / major)) < 1e-6;
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [sx] = this.worldToScreen(x, 0);
      context.strokeStyle = isMajor(x) ? GRID_COLORS.major : GRID_COLORS.line;
      context.beginPath();
      context.moveTo(Math.round(sx) + 0.5, 0);
      context.lineTo(Math.round(sx) + 0.5, h);
      context.stroke();
      context.fillText(`${formatMetres(x)}`, sx + 3, h - 52);
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, sy] = this.worldToScreen(0, y);
      context.strokeStyle = isMajor(y) ? GRID_COLORS.major : GRID_COLORS.line;
      context.beginPath();
      context.moveTo(0, Math.round(sy) + 0.5);
      context.lineTo(w, Math.round(sy) + 0.5);
      context.stroke();
      context.fillText(`${formatMetres(y)}`, 4, sy - 3);
    }
  }

  drawOverlay() {
    const context = this.overlay.getContext("2d");
    const [w, h] = this.cssSize;
    context.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    context.clearRect(0, 0, w, h);
    this.stats.overlayFrames += 1;
    const scene = this.scene;
    if (this.layers.trail) drawTrail(this, context, scene);
    this.stats.loopsDrawn = 0;
    if (this.layers.loops && scene?.loops?.length) drawLoops(this, context, scene.loops);
    if (this.layers.particles && scene?.particles) drawParticles(this, context, scene.particles);
    if (this.layers.scan && scene?.scan) {
      drawPoints(this, context, scene.scan, OVERLAY_COLORS.scan, 1.8);
    }
    for (const draw of this.extraLayers) draw(this, context);
    if (this.pose) drawPose(this, context, this.pose);
  }
}

export function degradationDegree(pose) {
  const value = pose?.degradation ?? pose?.diagnostics?.degradation;
  if (value == null) return NaN;
  if (typeof value === "number") return value;
  return Number(value.degree ?? value.value ?? NaN);
}

export function formatMetres(value) {
  const rounded = Math.abs(value) < 1e-9 ? 0 : value;
  return Number.isInteger(Math.round(rounded * 10) / 10) ? `${Math.round(rounded)}` : rounded.toFixed(1);
}

export function niceScaleBar(scale) {
  const target = 120 / scale; // metres in about 120 px
  const step = NICE_STEPS.slice().reverse().find((value) => value <= target) ?? NICE_STEPS[0];
  return { metres: step, pixels: step * scale };
}
