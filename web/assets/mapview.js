// Live occupancy-grid view: a cell-per-pixel offscreen canvas holds the grid (updated only from
// map_full / map_delta), and two stacked screen canvases draw it: the base layer (grid blit,
// metric grid) redraws only when the view or the map changes; the overlay layer (pose, covariance,
// trail, scan, particles) redraws per pose. Nothing decodes or repaints the whole grid per pose.

export const COLORS = {
  outside: [214, 220, 227],
  unknown: [230, 234, 239],
  free: [255, 255, 255],
  occupied: [31, 44, 58],
  grid: "rgba(90, 110, 130, 0.16)",
  gridMajor: "rgba(90, 110, 130, 0.30)",
  gridLabel: "rgba(70, 85, 100, 0.75)",
  trail: "#0891b2",
  degraded: "#d97706",
  scan: "rgba(225, 29, 72, 0.85)",
  particle: "rgba(109, 40, 217, 0.55)",
  pose: "#0b5f76",
  ellipse: "rgba(14, 116, 144, 0.16)",
  ellipseEdge: "rgba(14, 116, 144, 0.75)",
};

// 95 % confidence region of a 2-D Gaussian: sqrt(chi2(2 dof, 0.95)).
const ELLIPSE_SIGMA = Math.sqrt(5.991);
const NICE_STEPS = [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500];

/** RGBA (little-endian uint32) for each ROS cell value -1..100, indexed by value & 0xff. */
function buildPalette() {
  const palette = new Uint32Array(256);
  const pack = ([r, g, b]) => (255 << 24) | (b << 16) | (g << 8) | r;
  for (let index = 0; index < 256; index++) {
    const value = index > 127 ? index - 256 : index;
    if (value < 0 || value > 100) {
      palette[index] = pack(COLORS.unknown);
      continue;
    }
    // Probability ramp from free to occupied; values near 50 stay close to unknown grey.
    const p = value / 100;
    const mix = (a, b) => Math.round(a + (b - a) * p);
    palette[index] = pack([
      mix(COLORS.free[0], COLORS.occupied[0]),
      mix(COLORS.free[1], COLORS.occupied[1]),
      mix(COLORS.free[2], COLORS.occupied[2]),
    ]);
  }
  return palette;
}

const PALETTE = buildPalette();

/** [colMin, rowMin, colMax, rowMax] (inclusive) of known cells (0..100), or null if none. */
export function knownBounds(cells, width, height) {
  let colMin = width;
  let colMax = -1;
  let rowMin = height;
  let rowMax = -1;
  for (let row = 0; row < height; row++) {
    const offset = row * width;
    let first = -1;
    let last = -1;
    for (let col = 0; col < width; col++) {
      if (cells[offset + col] >= 0) {
        if (first < 0) first = col;
        last = col;
      }
    }
    if (first < 0) continue;
    if (row < rowMin) rowMin = row;
    rowMax = row;
    if (first < colMin) colMin = first;
    if (last > colMax) colMax = last;
  }
  return colMax < 0 ? null : [colMin, rowMin, colMax, rowMax];
}

function unionBounds(a, b) {
  if (!a) return b;
  if (!b) return a;
  return [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.max(a[2], b[2]), Math.max(a[3], b[3])];
}

/** Write int8 cells (row 0 = lowest y) into RGBA pixels (row 0 = top), flipping rows. */
export function paintCells(cells, width, height, pixels32) {
  for (let row = 0; row < height; row++) {
    const src = row * width;
    const dst = (height - 1 - row) * width;
    for (let col = 0; col < width; col++) pixels32[dst + col] = PALETTE[cells[src + col] & 0xff];
  }
}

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
    this.layers = { scan: true, trail: true, particles: false, grid: true };
    this.follow = false;
    this.autoFit = true; // keep the growing map fitted until the user pans or zooms
    this.pose = null;
    this.scene = null;
    this.trailTail = []; // poses since the last scene message: [x, y, degraded]
    this.degradedSpans = []; // [x, y, degraded] history from pose messages
    this.baseDirty = true;
    this.overlayDirty = true;
    // Counters for tests and the benchmark: frames drawn per layer and time spent drawing (ms).
    this.stats = { baseFrames: 0, overlayFrames: 0, baseMs: 0, overlayMs: 0, poses: 0, markerScreen: null };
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
    canvas.addEventListener("pointerdown", (event) => {
      this.autoFit = false;
      drag = { x: event.clientX, y: event.clientY, center: [...this.center] };
      canvas.setPointerCapture(event.pointerId);
      canvas.classList.add("dragging");
    });
    canvas.addEventListener("pointerup", (event) => {
      drag = null;
      canvas.releasePointerCapture(event.pointerId);
      canvas.classList.remove("dragging");
    });
    canvas.addEventListener("pointermove", (event) => {
      const rect = canvas.getBoundingClientRect();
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
    context.fillStyle = `rgb(${COLORS.outside.join(",")})`;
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
    context.fillStyle = COLORS.gridLabel;
    const major = step * 5;
    const isMajor = (value) => Math.abs(value / major - Math.round(value / major)) < 1e-6;
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [sx] = this.worldToScreen(x, 0);
      context.strokeStyle = isMajor(x) ? COLORS.gridMajor : COLORS.grid;
      context.beginPath();
      context.moveTo(Math.round(sx) + 0.5, 0);
      context.lineTo(Math.round(sx) + 0.5, h);
      context.stroke();
      context.fillText(`${formatMetres(x)}`, sx + 3, h - 52);
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, sy] = this.worldToScreen(0, y);
      context.strokeStyle = isMajor(y) ? COLORS.gridMajor : COLORS.grid;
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
    if (this.layers.trail) this.drawTrail(context, scene);
    if (this.layers.particles && scene?.particles) this.drawParticles(context, scene.particles);
    if (this.layers.scan && scene?.scan) this.drawPoints(context, scene.scan, COLORS.scan, 1.8);
    if (this.pose) this.drawPose(context, this.pose);
  }

  drawTrail(context, scene) {
    const points = [];
    for (const point of scene?.trajectory || []) points.push(point);
    for (const point of this.trailTail) points.push(point);
    if (points.length < 2) return;
    context.lineJoin = "round";
    context.lineCap = "round";
    context.lineWidth = 2;
    context.strokeStyle = COLORS.trail;
    context.beginPath();
    points.forEach(([x, y], index) => {
      const [sx, sy] = this.worldToScreen(x, y);
      if (index === 0) context.moveTo(sx, sy);
      else context.lineTo(sx, sy);
    });
    context.stroke();
    // Corridor-like (degenerate) stretches: from the scene's per-point flags when the server sends
    // them, else from the degradation degree carried by the pose messages.
    const flags = scene?.trajectory_degraded;
    const spans = flags && flags.length === scene.trajectory.length
      ? scene.trajectory.map(([x, y], i) => [x, y, flags[i] >= 0.5 || flags[i] === true])
      : this.degradedSpans;
    context.strokeStyle = COLORS.degraded;
    context.lineWidth = 4;
    context.beginPath();
    for (let i = 1; i < spans.length; i++) {
      if (!spans[i][2] || !spans[i - 1][2]) continue;
      const [ax, ay] = this.worldToScreen(spans[i - 1][0], spans[i - 1][1]);
      const [bx, by] = this.worldToScreen(spans[i][0], spans[i][1]);
      context.moveTo(ax, ay);
      context.lineTo(bx, by);
    }
    context.stroke();
  }

  drawPoints(context, points, color, size) {
    context.fillStyle = color;
    const half = size / 2;
    for (const [x, y] of points) {
      const [sx, sy] = this.worldToScreen(x, y);
      context.fillRect(sx - half, sy - half, size, size);
    }
  }

  drawParticles(context, particles) {
    context.strokeStyle = COLORS.particle;
    context.fillStyle = COLORS.particle;
    context.lineWidth = 1;
    context.beginPath();
    for (const [x, y, theta] of particles) {
      const [sx, sy] = this.worldToScreen(x, y);
      context.moveTo(sx + 1.6, sy);
      context.arc(sx, sy, 1.6, 0, 2 * Math.PI);
      context.moveTo(sx, sy);
      context.lineTo(sx + 7 * Math.cos(theta), sy - 7 * Math.sin(theta));
    }
    context.fill();
    context.stroke();
  }

  drawPose(context, pose) {
    const [sx, sy] = this.worldToScreen(pose.x, pose.y);
    const cov = pose.covariance;
    if (cov && cov.length >= 5 && Number.isFinite(cov[0])) {
      const [a, b, d] = [cov[0], cov[1], cov[4]];
      // Eigen-decomposition of the 2x2 position covariance.
      const trace = (a + d) / 2;
      const disc = Math.sqrt(Math.max(0, ((a - d) / 2) ** 2 + b * b));
      const major = Math.sqrt(Math.max(0, trace + disc)) * ELLIPSE_SIGMA * this.scale;
      const minor = Math.sqrt(Math.max(0, trace - disc)) * ELLIPSE_SIGMA * this.scale;
      const angle = 0.5 * Math.atan2(2 * b, a - d);
      if (major > 0.5) {
        context.beginPath();
        context.ellipse(sx, sy, major, Math.max(minor, 0.5), -angle, 0, 2 * Math.PI);
        context.fillStyle = COLORS.ellipse;
        context.fill();
        context.strokeStyle = COLORS.ellipseEdge;
        context.lineWidth = 1.2;
        context.stroke();
      }
    }
    // Oriented marker, constant size on screen.
    const c = Math.cos(pose.theta);
    const s = Math.sin(pose.theta);
    const shape = [
      [13, 0],
      [-8, 7.5],
      [-4, 0],
      [-8, -7.5],
    ].map(([u, v]) => [sx + u * c - v * s, sy - (u * s + v * c)]);
    context.beginPath();
    shape.forEach(([x, y], index) => (index ? context.lineTo(x, y) : context.moveTo(x, y)));
    context.closePath();
    context.fillStyle = COLORS.pose;
    context.strokeStyle = "#ffffff";
    context.lineWidth = 2;
    context.lineJoin = "round";
    context.stroke();
    context.fill();
    this.stats.markerScreen = [sx, sy];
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
