// Drawing object outlines on a canvas laid over the environment image.

export const STYLES = {
  idle: { stroke: "rgba(255, 255, 255, 0.9)", shadow: "rgba(0, 0, 0, 0.7)", width: 1.5, fill: null, dash: [6, 4] },
  hover: { stroke: "#facc15", shadow: "rgba(0, 0, 0, 0.7)", width: 3, fill: "rgba(250, 204, 21, 0.15)", dash: [] },
  // magenta and cyan: colours no block has (red, green, blue, yellow, white, wood)
  selected: { stroke: "#d946ef", shadow: "rgba(255, 255, 255, 0.95)", width: 4, fill: "rgba(217, 70, 239, 0.30)", dash: [] },
  guess: { stroke: "#22d3ee", shadow: "rgba(0, 0, 0, 0.8)", width: 3, fill: null, dash: [6, 4] },
};

/** Where, inside an image pixel, an outline vertex lies: its centre. */
export const PIXEL_CENTRE = 0.5;

/** Size the canvas backing store to its displayed size times the device pixel ratio; returns the CSS size. */
export function fitCanvas(canvas, cssWidth, cssHeight) {
  const ratio = window.devicePixelRatio || 1;
  canvas.style.width = `${cssWidth}px`;
  canvas.style.height = `${cssHeight}px`;
  canvas.width = Math.max(1, Math.round(cssWidth * ratio));
  canvas.height = Math.max(1, Math.round(cssHeight * ratio));
  return { ratio, cssWidth, cssHeight };
}

/** Trace one polygon (image pixels) as a closed path. */
function tracePolygon(context, polygon) {
  context.beginPath();
  polygon.forEach(([x, y], index) => (index ? context.lineTo(x, y) : context.moveTo(x, y)));
  context.closePath();
}

/** Draw one outline in the given style; widths are in CSS pixels whatever the image scale. */
function drawOutline(context, polygon, style, pixelsPerImagePixel) {
  if (polygon.length < 2) return;
  tracePolygon(context, polygon);
  if (style.fill) {
    context.fillStyle = style.fill;
    context.fill();
  }
  context.setLineDash(style.dash.map((d) => d / pixelsPerImagePixel));
  context.lineJoin = "round";
  context.strokeStyle = style.shadow;
  context.lineWidth = (style.width + 2) / pixelsPerImagePixel;
  context.stroke();
  context.strokeStyle = style.stroke;
  context.lineWidth = style.width / pixelsPerImagePixel;
  context.stroke();
}

/**
 * Redraw every outline: styleOf(objectId) names a key of STYLES, a list of keys, or null to skip.
 * view ({x, y, width, height}, image pixels) is the part of the image the canvas covers; the
 * canvas must already be fitted. A background image, if given, is drawn first (the feedback
 * thumbnail) at its full size imageSize ({width, height}).
 */
export function drawOutlines(canvas, objects, view, styleOf, background = null, imageSize = null) {
  const context = canvas.getContext("2d");
  context.setTransform(1, 0, 0, 1, 0, 0);
  context.clearRect(0, 0, canvas.width, canvas.height);
  const scaleX = canvas.width / view.width;
  const scaleY = canvas.height / view.height;
  context.setTransform(scaleX, 0, 0, scaleY, -view.x * scaleX, -view.y * scaleY);
  if (background && imageSize) context.drawImage(background, 0, 0, imageSize.width, imageSize.height);
  // outline vertices are boundary pixels (OpenCV contours): pixel (i, j) is centred at (i + ½, j + ½)
  context.translate(PIXEL_CENTRE, PIXEL_CENTRE);
  const cssPerImagePixel = canvas.width / (window.devicePixelRatio || 1) / view.width;
  const order = { idle: 0, hover: 1, selected: 2, guess: 3 }; // the dashed guess on top
  const styled = objects
    .flatMap((object) => [styleOf(object.id)].flat().filter(Boolean).map((name) => ({ object, name })))
    .sort((a, b) => order[a.name] - order[b.name]);
  for (const { object, name } of styled) {
    drawOutline(context, object.outline, STYLES[name], cssPerImagePixel);
  }
}
