// Small dependency-free SVG charts: metric-over-iteration lines with SD error bars, and
// top-down task-plane path plots (desired motion, references, GMR mean with band, via-points).

const NS = "http://www.w3.org/2000/svg";

function s(tag, attrs = {}, text) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) el.setAttribute(k, String(v));
  if (text !== undefined) el.textContent = text;
  return el;
}

/** About `count` round tick values covering [lo, hi]. */
export function niceTicks(lo, hi, count = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((st) => st >= raw) || 10 * mag;
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) ticks.push(+v.toFixed(10));
  return ticks;
}

/** [lo, hi] padded by `pad`; a single value gets ±20 % of itself (±1 around 0). */
export function extent(values, pad = 0.08) {
  const finite = values.filter((v) => Number.isFinite(v));
  if (!finite.length) return [0, 1];
  let lo = Math.min(...finite);
  let hi = Math.max(...finite);
  if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) {
    const half = Math.abs(hi) * 0.2 || 1;
    return [lo - half, hi + half];
  }
  const d = (hi - lo) * pad;
  return [lo - d, hi + d];
}

/** Tick labels with as many decimals as the tick step needs ("0.005", "2.5", "40"). */
export function tickLabels(ticks) {
  const step = ticks.length > 1 ? Math.abs(ticks[1] - ticks[0]) : Math.abs(ticks[0]) || 1;
  const decimals = Math.min(6, Math.max(0, -Math.floor(Math.log10(step) + 1e-9)));
  return ticks.map((t) => (Math.abs(t) >= 1e5 ? t.toExponential(1) : t.toFixed(decimals)));
}

function label(v) {
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-4 || a >= 1e5) ? v.toExponential(1) : String(+v.toPrecision(3));
}

/**
 * Line chart. opts: {title, xLabel, yLabel, series: [{label, color, points: [{x, y, sd, title}]}],
 * integerX, xTicks, xFormat}. Points are <circle class="pt">; SD bars are <line class="err">.
 * xTicks (values) and xFormat (value -> text) override the x axis, e.g. for dates.
 */
export function lineChart(opts) {
  const W = 460, H = 260, m = { l: 58, r: 14, t: 30, b: 42 };
  const svg = s("svg", { class: "chart", viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": opts.title });
  svg.append(s("text", { x: m.l, y: 18, class: "title" }, opts.title));
  const pts = opts.series.flatMap((se) => se.points.filter((p) => Number.isFinite(p.y)));
  if (!pts.length) {
    svg.append(s("text", { x: W / 2, y: H / 2, "text-anchor": "middle" }, "No data yet: it appears after the first repetition."));
    return svg;
  }
  const [x0, x1] = opts.integerX && pts.length === 1 ? [pts[0].x - 0.5, pts[0].x + 0.5] : extent(pts.map((p) => p.x), 0.05);
  const [y0, y1] = extent(pts.flatMap((p) => [p.y - (p.sd || 0), p.y + (p.sd || 0)]));
  const X = (x) => m.l + ((x - x0) / (x1 - x0)) * (W - m.l - m.r);
  const Y = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);
  const yt = niceTicks(y0, y1);
  tickLabels(yt).forEach((text, i) => {
    svg.append(s("line", { x1: m.l, x2: W - m.r, y1: Y(yt[i]), y2: Y(yt[i]), class: "grid" }));
    svg.append(s("text", { x: m.l - 6, y: Y(yt[i]) + 4, "text-anchor": "end", class: "tick" }, text));
  });
  const xt = opts.xTicks || (opts.integerX ? niceTicks(x0, x1).filter((t) => Number.isInteger(t)) : niceTicks(x0, x1));
  const xText = opts.xFormat ? xt.map(opts.xFormat) : tickLabels(xt);
  xText.forEach((text, i) => svg.append(s("text", { x: X(xt[i]), y: H - m.b + 16, "text-anchor": "middle", class: "tick xtick" }, text)));
  svg.append(s("line", { x1: m.l, x2: m.l, y1: m.t, y2: H - m.b, class: "axis" }));
  svg.append(s("line", { x1: m.l, x2: W - m.r, y1: H - m.b, y2: H - m.b, class: "axis" }));
  svg.append(s("text", { x: (W + m.l) / 2, y: H - 6, "text-anchor": "middle" }, opts.xLabel || ""));
  svg.append(s("text", { x: 14, y: (H - m.b + m.t) / 2, transform: `rotate(-90 14 ${(H - m.b + m.t) / 2})`, "text-anchor": "middle" }, opts.yLabel || ""));
  opts.series.forEach((se, k) => {
    const good = se.points.filter((p) => Number.isFinite(p.y));
    if (good.length > 1) {
      svg.append(s("polyline", { points: good.map((p) => `${X(p.x)},${Y(p.y)}`).join(" "), fill: "none", stroke: se.color, "stroke-width": 2 }));
    }
    for (const p of good) {
      if (p.sd) {
        svg.append(s("line", { class: "err", x1: X(p.x), x2: X(p.x), y1: Y(p.y - p.sd), y2: Y(p.y + p.sd), stroke: se.color, "stroke-width": 1.5 }));
      }
      const dot = s("circle", { class: "pt", cx: X(p.x), cy: Y(p.y), r: 4, fill: se.color });
      dot.append(s("title", {}, p.title || `${se.label}: ${label(p.y)}${p.sd ? " ± " + label(p.sd) : ""} (${opts.xLabel || "x"} ${p.x})`));
      svg.append(dot);
    }
    if (opts.series.length > 1) svg.append(s("text", { x: W - m.r - 4, y: m.t + 4 + 15 * k, "text-anchor": "end", fill: se.color }, se.label));
  });
  return svg;
}

/** Half-widths of a k-SD band along the path normal; returns a closed polygon [[x, y]]. */
export function bandPolygon(mean, sd, k = 2) {
  const upper = [], lower = [];
  for (let i = 0; i < mean.length; i++) {
    const a = mean[Math.max(0, i - 1)], b = mean[Math.min(mean.length - 1, i + 1)];
    let tx = b[0] - a[0], ty = b[1] - a[1];
    const n = Math.hypot(tx, ty) || 1;
    tx /= n; ty /= n;
    const nx = -ty, ny = tx;
    const w = k * Math.hypot((sd[i] ? sd[i][0] : 0) * nx, (sd[i] ? sd[i][1] : 0) * ny);
    upper.push([mean[i][0] + nx * w, mean[i][1] + ny * w]);
    lower.push([mean[i][0] - nx * w, mean[i][1] - ny * w]);
  }
  return upper.concat(lower.reverse());
}

/**
 * Top-down task-plane plot (robot-base frame, metres): horizontal = y, vertical = x (x grows
 * downward, toward the patient). opts: {title, box: {x: [lo, hi], y: [lo, hi]}, paths: [{label,
 * color, points: [[x, y]], dash, closed, width, fill, opacity}], markers: [{x, y, color, label}],
 * markerLegend: {label, color} or null (default: red "via-points")}.
 */
export function pathChart(opts) {
  const W = 460, H = 420, m = 34;
  const svg = s("svg", { class: "chart", viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": opts.title });
  svg.append(s("text", { x: m, y: 18, class: "title" }, opts.title));
  const xs = [...opts.box.x], ys = [...opts.box.y];
  const scale = Math.min((W - 2 * m) / (ys[1] - ys[0]), (H - 2 * m - 30) / (xs[1] - xs[0]));
  const PX = (p) => m + (p[1] - ys[0]) * scale;
  const PY = (p) => m + 10 + (p[0] - xs[0]) * scale;
  svg.append(s("rect", { x: PX([xs[0], ys[0]]), y: PY([xs[0], ys[0]]), width: (ys[1] - ys[0]) * scale, height: (xs[1] - xs[0]) * scale, fill: "#f7f9fc", stroke: "#c9d2dc", "stroke-dasharray": "4 3" }));
  for (const path of opts.paths) {
    if (!path.points || path.points.length < 2) continue;
    const pts = path.points.map((p) => `${PX(p).toFixed(1)},${PY(p).toFixed(1)}`).join(" ");
    const tag = path.closed || path.fill ? "polygon" : "polyline";
    svg.append(s(tag, {
      class: "path", "data-label": path.label, points: pts, fill: path.fill || "none",
      "fill-opacity": path.opacity, stroke: path.fill ? "none" : path.color,
      "stroke-width": path.width || 2, "stroke-dasharray": path.dash,
    }));
  }
  for (const mk of opts.markers || []) {
    const dot = s("circle", { class: "marker", cx: PX([mk.x, mk.y]), cy: PY([mk.x, mk.y]), r: mk.r || 6, fill: mk.color, stroke: "#fff", "stroke-width": 1.5 });
    if (mk.label) dot.append(s("title", {}, mk.label));
    svg.append(dot);
  }
  const markerLegend = opts.markerLegend === undefined ? { label: opts.markerLabel || "via-points", color: "#dc1e1e" } : opts.markerLegend;
  const legend = opts.paths.filter((p) => p.label && !p.fill).concat((opts.markers || []).length && markerLegend ? [markerLegend] : []);
  legend.forEach((p, k) => {
    svg.append(s("line", { x1: m + 140 * (k % 3), x2: m + 140 * (k % 3) + 18, y1: H - 24 + 14 * Math.floor(k / 3) - 4, y2: H - 24 + 14 * Math.floor(k / 3) - 4, stroke: p.color, "stroke-width": 3, "stroke-dasharray": p.dash }));
    svg.append(s("text", { x: m + 140 * (k % 3) + 22, y: H - 24 + 14 * Math.floor(k / 3) }, p.label));
  });
  svg.append(s("text", { x: W - m, y: H - 40, "text-anchor": "end", class: "muted" }, "y [m] →, x [m] ↓ (robot base)"));
  svg.toTask = (vx, vy) => [xs[0] + (vy - m - 10) / scale, ys[0] + (vx - m) / scale]; // viewBox -> [x, y]
  return svg;
}

/** Closed copy of a polygon's corner list (for drawing x_e). */
export function closed(corners) {
  return corners.length ? corners.concat([corners[0]]) : corners;
}
