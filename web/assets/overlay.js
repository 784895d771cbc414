// Overlay layer of the live map: trail (corridor stretches amber), loop-closure edges, scan
// points, particles, and the pose marker with its covariance ellipse. Each function draws with ``view.worldToScreen``.

export const OVERLAY_COLORS = {
  trail: "#0891b2",
  degraded: "#d97706",
  scan: "rgba(225, 29, 72, 0.85)",
  particle: "rgba(109, 40, 217, 0.55)",
  loop: "#d946ef",
  pose: "#0b5f76",
  ellipse: "rgba(14, 116, 144, 0.16)",
  ellipseEdge: "rgba(14, 116, 144, 0.75)",
};

// 95 % confidence region of a 2-D Gaussian: sqrt(chi2(2 dof, 0.95)).
const ELLIPSE_SIGMA = Math.sqrt(5.991);

export function drawTrail(view, context, scene) {
  const points = [];
  for (const point of scene?.trajectory || []) points.push(point);
  for (const point of view.trailTail) points.push(point);
  if (points.length < 2) return;
  context.lineJoin = "round";
  context.lineCap = "round";
  context.lineWidth = 2;
  context.strokeStyle = OVERLAY_COLORS.trail;
  context.beginPath();
  points.forEach(([x, y], index) => {
    const [sx, sy] = view.worldToScreen(x, y);
    if (index === 0) context.moveTo(sx, sy);
    else context.lineTo(sx, sy);
  });
  context.stroke();
  // Corridor-like (degenerate) stretches: from the scene's per-point flags when the server sends
  // them, else from the degradation degree carried by the pose messages.
  const flags = scene?.trajectory_degraded;
  const spans = flags && flags.length === scene.trajectory.length
    ? scene.trajectory.map(([x, y], i) => [x, y, flags[i] >= 0.5 || flags[i] === true])
    : view.degradedSpans;
  context.strokeStyle = OVERLAY_COLORS.degraded;
  context.lineWidth = 4;
  context.beginPath();
  for (let i = 1; i < spans.length; i++) {
    if (!spans[i][2] || !spans[i - 1][2]) continue;
    const [ax, ay] = view.worldToScreen(spans[i - 1][0], spans[i - 1][1]);
    const [bx, by] = view.worldToScreen(spans[i][0], spans[i][1]);
    context.moveTo(ax, ay);
    context.lineTo(bx, by);
  }
  context.stroke();
}

// Loop closures: a thin line from each closure's anchor node to the node that closed it, with a
// dot at both ends. ``loops`` is the scene's [[x0, y0, x1, y1], ...] (map frame, m).
export function drawLoops(view, context, loops) {
  context.strokeStyle = OVERLAY_COLORS.loop;
  context.fillStyle = OVERLAY_COLORS.loop;
  context.lineWidth = 1.25;
  context.beginPath();
  for (const [x0, y0, x1, y1] of loops) {
    const [ax, ay] = view.worldToScreen(x0, y0);
    const [bx, by] = view.worldToScreen(x1, y1);
    context.moveTo(ax, ay);
    context.lineTo(bx, by);
  }
  context.stroke();
  context.beginPath();
  for (const [x0, y0, x1, y1] of loops) {
    for (const [x, y] of [[x0, y0], [x1, y1]]) {
      const [sx, sy] = view.worldToScreen(x, y);
      context.moveTo(sx + 2.2, sy);
      context.arc(sx, sy, 2.2, 0, 2 * Math.PI);
    }
  }
  context.fill();
  view.stats.loopsDrawn = loops.length;
}

export function drawPoints(view, context, points, color, size) {
  context.fillStyle = color;
  const half = size / 2;
  for (const [x, y] of points) {
    const [sx, sy] = view.worldToScreen(x, y);
    context.fillRect(sx - half, sy - half, size, size);
  }
}

export function drawParticles(view, context, particles) {
  context.strokeStyle = OVERLAY_COLORS.particle;
  context.fillStyle = OVERLAY_COLORS.particle;
  context.lineWidth = 1;
  context.beginPath();
  for (const [x, y, theta] of particles) {
    const [sx, sy] = view.worldToScreen(x, y);
    context.moveTo(sx + 1.6, sy);
    context.arc(sx, sy, 1.6, 0, 2 * Math.PI);
    context.moveTo(sx, sy);
    context.lineTo(sx + 7 * Math.cos(theta), sy - 7 * Math.sin(theta));
  }
  context.fill();
  context.stroke();
}

export function drawPose(view, context, pose) {
  const [sx, sy] = view.worldToScreen(pose.x, pose.y);
  const cov = pose.covariance;
  if (cov && cov.length >= 5 && Number.isFinite(cov[0])) {
    const [a, b, d] = [cov[0], cov[1], cov[4]];
    // Eigen-decomposition of the 2x2 position covariance.
    const trace = (a + d) / 2;
    const disc = Math.sqrt(Math.max(0, ((a - d) / 2) ** 2 + b * b));
    const major = Math.sqrt(Math.max(0, trace + disc)) * ELLIPSE_SIGMA * view.scale;
    const minor = Math.sqrt(Math.max(0, trace - disc)) * ELLIPSE_SIGMA * view.scale;
    const angle = 0.5 * Math.atan2(2 * b, a - d);
    if (major > 0.5) {
      context.beginPath();
      context.ellipse(sx, sy, major, Math.max(minor, 0.5), -angle, 0, 2 * Math.PI);
      context.fillStyle = OVERLAY_COLORS.ellipse;
      context.fill();
      context.strokeStyle = OVERLAY_COLORS.ellipseEdge;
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
  context.fillStyle = OVERLAY_COLORS.pose;
  context.strokeStyle = "#ffffff";
  context.lineWidth = 2;
  context.lineJoin = "round";
  context.stroke();
  context.fill();
  view.stats.markerScreen = [sx, sy];
}
