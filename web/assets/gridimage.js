// Grid image: ROS int8 cells (-1 unknown, 0..100) to RGBA pixels, and the explored bounds.

export const MAP_COLORS = {
  outside: [214, 220, 227],
  unknown: [230, 234, 239],
  free: [255, 255, 255],
  occupied: [31, 44, 58],
};

/** RGBA (little-endian uint32) for each ROS cell value -1..100, indexed by value & 0xff. */
function buildPalette() {
  const palette = new Uint32Array(256);
  const pack = ([r, g, b]) => (255 << 24) | (b << 16) | (g << 8) | r;
  for (let index = 0; index < 256; index++) {
    const value = index > 127 ? index - 256 : index;
    if (value < 0 || value > 100) {
      palette[index] = pack(MAP_COLORS.unknown);
      continue;
    }
    // Probability ramp from free to occupied; values near 50 stay close to unknown grey.
    const p = value / 100;
    const mix = (a, b) => Math.round(a + (b - a) * p);
    palette[index] = pack([
      mix(MAP_COLORS.free[0], MAP_COLORS.occupied[0]),
      mix(MAP_COLORS.free[1], MAP_COLORS.occupied[1]),
      mix(MAP_COLORS.free[2], MAP_COLORS.occupied[2]),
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

export function unionBounds(a, b) {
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
