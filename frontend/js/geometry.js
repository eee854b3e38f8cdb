// Hit-testing clicks against the objects' outline polygons (image pixels).

/** Whether point (x, y) lies inside the polygon [[x, y], ...] (even-odd rule). */
export function pointInPolygon(x, y, polygon) {
  let inside = false;
  for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i, i += 1) {
    const [xi, yi] = polygon[i];
    const [xj, yj] = polygon[j];
    if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

/** The polygon's area (shoelace formula, absolute value). */
export function polygonArea(polygon) {
  let twice = 0;
  for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i, i += 1) {
    twice += polygon[j][0] * polygon[i][1] - polygon[i][0] * polygon[j][1];
  }
  return Math.abs(twice) / 2;
}

/** Distance from point (x, y) to the segment from a to b. */
function distanceToSegment(x, y, [ax, ay], [bx, by]) {
  const dx = bx - ax;
  const dy = by - ay;
  const lengthSquared = dx * dx + dy * dy;
  const t = lengthSquared ? Math.max(0, Math.min(1, ((x - ax) * dx + (y - ay) * dy) / lengthSquared)) : 0;
  return Math.hypot(x - (ax + t * dx), y - (ay + t * dy));
}

/** Distance from point (x, y) to the polygon's boundary. */
export function distanceToPolygon(x, y, polygon) {
  let best = Infinity;
  for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i, i += 1) {
    best = Math.min(best, distanceToSegment(x, y, polygon[j], polygon[i]));
  }
  return best;
}

/**
 * The id of the object at image point (x, y): the smallest outline containing it,
 * else the nearest outline within tolerance (image pixels; fingers are imprecise), else null.
 */
export function hitTest(objects, x, y, tolerance = 0) {
  let hit = null;
  let hitArea = Infinity;
  for (const object of objects) {
    if (object.outline.length >= 3 && pointInPolygon(x, y, object.outline)) {
      const area = polygonArea(object.outline);
      if (area < hitArea) [hit, hitArea] = [object.id, area];
    }
  }
  if (hit !== null || tolerance <= 0) return hit;
  let nearest = tolerance;
  for (const object of objects) {
    if (!object.outline.length) continue;
    const distance = distanceToPolygon(x, y, object.outline);
    if (distance <= nearest) [hit, nearest] = [object.id, distance];
  }
  return hit;
}

/**
 * Map a pointer position (client pixels) to image pixels: rect is where the view
 * ({x, y, width, height}, the part of the image shown, in image pixels) is displayed.
 */
export function clientToImage(clientX, clientY, rect, view) {
  return [
    view.x + ((clientX - rect.left) * view.width) / rect.width,
    view.y + ((clientY - rect.top) * view.height) / rect.height,
  ];
}

/**
 * The part of the image to show: the objects' bounding box with a margin (a share of its larger
 * side, at least minMargin pixels), widened to the image's aspect ratio, kept inside the image.
 * The blocks are small in the head camera's picture; this makes them larger on screen, and
 * every word of the lexicon is relative to the objects, so nothing a description needs is lost.
 */
export function viewBox(objects, imageWidth, imageHeight, { margin = 0.35, minMargin = 32 } = {}) {
  const full = { x: 0, y: 0, width: imageWidth, height: imageHeight };
  const points = objects.flatMap((object) => object.outline);
  if (!points.length) return full;
  const xs = points.map((p) => p[0]);
  const ys = points.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const pad = Math.max(minMargin, margin * Math.max(x1 - x0, y1 - y0));
  const aspect = imageWidth / imageHeight;
  let width = x1 - x0 + 2 * pad;
  let height = y1 - y0 + 2 * pad;
  if (width / height < aspect) width = height * aspect;
  else height = width / aspect;
  if (width >= imageWidth || height >= imageHeight) return full;
  const clamp = (value, low, high) => Math.min(Math.max(value, low), high);
  const x = clamp((x0 + x1) / 2 - width / 2, 0, imageWidth - width);
  const y = clamp((y0 + y1) / 2 - height / 2, 0, imageHeight - height);
  return { x, y, width, height };
}

/** The centroid of the polygon's vertices (good enough to place a label). */
export function vertexCentroid(polygon) {
  const n = polygon.length || 1;
  return [polygon.reduce((s, p) => s + p[0], 0) / n, polygon.reduce((s, p) => s + p[1], 0) / n];
}
