// A scenario drawn from above: the terrain (a track's corridor coloured by surface with
// its grades, or a grid's heights as shades), patches, the route polyline, the start and
// the goals, a scale bar and north. World frame: x east, y north (up on the canvas).
// `drawMarker` adds the chair's live position on top of a cached drawing.

export const SURFACE_COLORS = {
  tile: "#dfe3e8",
  linoleum: "#d5dcc8",
  asphalt: "#7c8087",
  pavement: "#c4bcae",
  carpet: "#c6a3c9",
  grass: "#8fbf76",
  gravel: "#b89b72",
};
const EXTRA_COLORS = ["#9cc3e6", "#e6c69c", "#b5e0d0", "#e0b5c8", "#c9c99c"];

export function surfaceColor(name) {
  if (SURFACE_COLORS[name]) return SURFACE_COLORS[name];
  let hash = 0;
  for (const ch of name) hash = (hash * 31 + ch.charCodeAt(0)) >>> 0;
  return EXTRA_COLORS[hash % EXTRA_COLORS.length];
}

/** The surfaces a scenario paints, in order of appearance. */
export function surfacesOf(detail) {
  const doc = detail.document || {};
  const names = [];
  const add = (n) => n && !names.includes(n) && names.push(n);
  const terrain = doc.terrain || {};
  if (terrain.kind === "track") (terrain.segments || []).forEach((s) => add(s.surface || "tile"));
  else add(terrain.surface || "tile");
  (doc.patches || []).forEach((p) => add(p.surface));
  (detail.surfaces || []).forEach(add);
  return names;
}

/**
 * Draw `detail` (ScenarioDetail) on `canvas` at `size` (CSS px; default the canvas's
 * own box). Returns the view transform {toPx(x, y) → [px, py], scale} for markers.
 */
export function drawScenario(canvas, detail, size = null) {
  const dpr = window.devicePixelRatio || 1;
  const cssW = (size ? size.width : canvas.clientWidth) || 400;
  const cssH = (size ? size.height : canvas.clientHeight) || 300;
  canvas.width = Math.round(cssW * dpr);
  canvas.height = Math.round(cssH * dpr);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = "#f7f8fa";
  ctx.fillRect(0, 0, cssW, cssH);

  const doc = detail.document || {};
  const terrain = doc.terrain || {};
  const route = detail.route_xy_m || [];
  const halfWidth = terrain.kind === "track" ? (terrain.width_m ?? 2) / 2 : 0;
  const bounds = boundsOf(route, doc, detail.goals || [], halfWidth + 0.5);
  const pad = 28;
  const scale = Math.min((cssW - 2 * pad) / (bounds.x1 - bounds.x0), (cssH - 2 * pad) / (bounds.y1 - bounds.y0));
  const ox = (cssW - scale * (bounds.x1 - bounds.x0)) / 2;
  const oy = (cssH - scale * (bounds.y1 - bounds.y0)) / 2;
  const toPx = (x, y) => [ox + (x - bounds.x0) * scale, cssH - oy - (y - bounds.y0) * scale];

  if (terrain.kind === "grid") drawGrid(ctx, terrain, toPx, scale);
  else if (terrain.kind === "track") drawTrack(ctx, terrain, route, toPx, scale);
  drawPatches(ctx, doc.patches || [], toPx, scale);
  drawRoute(ctx, route, toPx);
  drawStart(ctx, doc, route, toPx);
  drawGoals(ctx, detail.goals || [], toPx, scale);
  drawScale(ctx, scale, cssW, cssH);
  drawNorth(ctx, cssW);
  return { toPx, scale };
}

function boundsOf(route, doc, goals, margin) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  const take = (x, y, r = 0) => {
    if (!Number.isFinite(x) || !Number.isFinite(y)) return;
    x0 = Math.min(x0, x - r); x1 = Math.max(x1, x + r);
    y0 = Math.min(y0, y - r); y1 = Math.max(y1, y + r);
  };
  route.forEach(([x, y]) => take(x, y, margin));
  goals.forEach((g) => take(g.x_m, g.y_m, g.radius_m || 1));
  const terrain = doc.terrain || {};
  if (terrain.kind === "grid" && Array.isArray(terrain.heights_m)) {
    const [gx, gy] = terrain.origin_m || [0, 0];
    const n = terrain.heights_m.length;
    const m = (terrain.heights_m[0] || []).length;
    take(gx, gy);
    take(gx + (n - 1) * terrain.spacing_m, gy + (m - 1) * terrain.spacing_m);
  }
  if (!Number.isFinite(x0)) return { x0: -5, y0: -5, x1: 5, y1: 5 };
  const minSpan = 4;
  if (x1 - x0 < minSpan) { const c = (x0 + x1) / 2; x0 = c - minSpan / 2; x1 = c + minSpan / 2; }
  if (y1 - y0 < minSpan) { const c = (y0 + y1) / 2; y0 = c - minSpan / 2; y1 = c + minSpan / 2; }
  return { x0, y0, x1, y1 };
}

/** Split the route into the track's segments by arc length and paint each corridor piece. */
function drawTrack(ctx, terrain, route, toPx, scale) {
  const segments = terrain.segments || [];
  if (route.length < 2 || !segments.length) return;
  const cum = [0];
  for (let i = 1; i < route.length; i++) {
    cum.push(cum[i - 1] + Math.hypot(route[i][0] - route[i - 1][0], route[i][1] - route[i - 1][1]));
  }
  const total = segments.reduce((a, s) => a + (s.length_m || 0), 0) || cum[cum.length - 1];
  const k = cum[cum.length - 1] / total;
  const width = (terrain.width_m ?? 2) * scale;
  ctx.lineCap = "butt";
  ctx.lineJoin = "round";
  let s0 = 0;
  let i = 0;
  const labels = [];
  for (const seg of segments) {
    const s1 = s0 + (seg.length_m || 0) * k;
    const pts = [];
    while (i < route.length && cum[i] <= s1 + 1e-9) pts.push(route[i++]);
    if (i < route.length) pts.push(route[i]);
    if (pts.length >= 2) {
      ctx.strokeStyle = surfaceColor(seg.surface || "tile");
      ctx.lineWidth = Math.max(width, 3);
      ctx.beginPath();
      pts.forEach(([x, y], j) => (j ? ctx.lineTo(...toPx(x, y)) : ctx.moveTo(...toPx(x, y))));
      ctx.stroke();
      const grade = seg.grade_pct || 0;
      const cross = seg.cross_slope_pct || 0;
      if (grade || cross) {
        const mid = pts[Math.floor(pts.length / 2)];
        const pct = (v) => `${Number(Math.abs(v).toFixed(1))} %`;
        const text = [grade ? `${grade > 0 ? "▲" : "▼"} ${pct(grade)}` : "", cross ? `⟂ ${cross < 0 ? "−" : ""}${pct(cross)}` : ""].filter(Boolean).join("  ");
        labels.push([toPx(mid[0], mid[1]), text]);
      }
    }
    s0 = s1;
    if (i > 0) i--; // the boundary point starts the next piece too
  }
  ctx.font = "bold 12px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  for (const [[px, py], text] of labels) {
    const w = ctx.measureText(text).width + 8;
    ctx.fillStyle = "rgba(255,255,255,0.92)";
    ctx.fillRect(px - w / 2, py - 17 - 8, w, 16);
    ctx.fillStyle = "#1f2328";
    ctx.fillText(text, px, py - 17);
  }
}

function drawGrid(ctx, terrain, toPx, scale) {
  const rows = terrain.heights_m;
  if (!Array.isArray(rows) || !rows.length) return;
  let lo = Infinity, hi = -Infinity;
  for (const r of rows) for (const v of r) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  const [gx, gy] = terrain.origin_m || [0, 0];
  const sp = terrain.spacing_m || 1;
  const cell = Math.max(1, sp * scale);
  const stepI = Math.max(1, Math.floor(1 / (sp * scale))); // at most ~one cell per pixel
  for (let i = 0; i < rows.length; i += stepI) {
    for (let j = 0; j < rows[i].length; j += stepI) {
      const f = hi > lo ? (rows[i][j] - lo) / (hi - lo) : 0.5;
      const shade = Math.round(235 - 110 * f);
      ctx.fillStyle = `rgb(${shade},${shade + 8},${shade - 10})`;
      const [px, py] = toPx(gx + i * sp, gy + j * sp);
      ctx.fillRect(px - (cell * stepI) / 2, py - (cell * stepI) / 2, cell * stepI + 0.5, cell * stepI + 0.5);
    }
  }
}

function drawPatches(ctx, patches, toPx, scale) {
  for (const patch of patches) {
    ctx.fillStyle = surfaceColor(patch.surface);
    ctx.strokeStyle = "#4b535b";
    ctx.lineWidth = 1;
    ctx.globalAlpha = 0.85;
    ctx.beginPath();
    if (Array.isArray(patch.polygon)) {
      patch.polygon.forEach(([x, y], j) => (j ? ctx.lineTo(...toPx(x, y)) : ctx.moveTo(...toPx(x, y))));
      ctx.closePath();
    } else if (patch.circle) {
      const [px, py] = toPx(patch.circle.x_m, patch.circle.y_m);
      ctx.arc(px, py, patch.circle.radius_m * scale, 0, 2 * Math.PI);
    }
    ctx.fill("evenodd");
    ctx.globalAlpha = 1;
    ctx.setLineDash([4, 3]);
    ctx.stroke();
    ctx.setLineDash([]);
  }
}

function drawRoute(ctx, route, toPx) {
  if (route.length < 2) return;
  ctx.strokeStyle = "#1f2328";
  ctx.lineWidth = 2;
  ctx.lineJoin = "round";
  ctx.setLineDash([]);
  ctx.beginPath();
  route.forEach(([x, y], j) => (j ? ctx.lineTo(...toPx(x, y)) : ctx.moveTo(...toPx(x, y))));
  ctx.stroke();
}

function drawStart(ctx, doc, route, toPx) {
  let x, y, heading;
  if (doc.start) {
    ({ x_m: x, y_m: y } = doc.start);
    heading = ((doc.start.heading_deg ?? 0) * Math.PI) / 180;
  } else if (route.length >= 2) {
    [x, y] = route[0];
    heading = Math.atan2(route[1][1] - y, route[1][0] - x);
  } else return;
  const [px, py] = toPx(x, y);
  ctx.save();
  ctx.translate(px, py);
  ctx.rotate(-heading);
  ctx.fillStyle = "#0b5cad";
  ctx.beginPath();
  ctx.moveTo(12, 0);
  ctx.lineTo(-7, 7);
  ctx.lineTo(-7, -7);
  ctx.closePath();
  ctx.fill();
  ctx.restore();
  label(ctx, px, py + 18, "start");
}

function drawGoals(ctx, goals, toPx, scale) {
  for (const g of goals) {
    const [px, py] = toPx(g.x_m, g.y_m);
    ctx.strokeStyle = "#1b7a3a";
    ctx.fillStyle = "rgba(27,122,58,0.18)";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.arc(px, py, Math.max(5, (g.radius_m || 1) * scale), 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
    label(ctx, px, py - Math.max(5, (g.radius_m || 1) * scale) - 9, `⚑ ${g.name}`);
  }
}

function label(ctx, x, y, text) {
  ctx.font = "12px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  const w = ctx.measureText(text).width + 8;
  ctx.fillStyle = "rgba(255,255,255,0.9)";
  ctx.fillRect(x - w / 2, y - 8, w, 16);
  ctx.fillStyle = "#1f2328";
  ctx.fillText(text, x, y);
}

function drawScale(ctx, scale, cssW, cssH) {
  const target = 90 / scale;
  const nice = [0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500].find((v) => v >= target * 0.6) || 1000;
  const px = nice * scale;
  const x = 12, y = cssH - 12;
  ctx.strokeStyle = "#1f2328";
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 5);
  ctx.stroke();
  ctx.font = "12px system-ui, sans-serif";
  ctx.textAlign = "left";
  ctx.textBaseline = "bottom";
  ctx.fillStyle = "#1f2328";
  ctx.fillText(`${nice} m`, x + 4, y - 4);
}

function drawNorth(ctx, cssW) {
  const x = cssW - 18, y = 14;
  ctx.fillStyle = "#1f2328";
  ctx.beginPath();
  ctx.moveTo(x, y); ctx.lineTo(x + 6, y + 14); ctx.lineTo(x - 6, y + 14);
  ctx.closePath();
  ctx.fill();
  ctx.font = "bold 11px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  ctx.fillText("N", x, y + 16);
}

/** The chair on the map: a dot with a heading tick. */
export function drawMarker(ctx, view, x, y, headingRad) {
  if (!Number.isFinite(x) || !Number.isFinite(y)) return;
  const [px, py] = view.toPx(x, y);
  ctx.save();
  ctx.translate(px, py);
  ctx.rotate(-(headingRad || 0));
  ctx.fillStyle = "#b00020";
  ctx.strokeStyle = "#ffffff";
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.arc(0, 0, 6, 0, 2 * Math.PI);
  ctx.fill();
  ctx.stroke();
  ctx.strokeStyle = "#b00020";
  ctx.lineWidth = 3;
  ctx.beginPath();
  ctx.moveTo(0, 0);
  ctx.lineTo(14, 0);
  ctx.stroke();
  ctx.restore();
}
