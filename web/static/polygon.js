// The custom-task editor: click to add a corner, drag a corner to move it, select one and
// remove it (button, Delete key or double-click), undo, clear. The textarea ("x, y" per
// line, metres) stays the source of truth; problems (too few corners, a self-crossing
// outline, corners outside the workspace) are said in plain words as you draw.

import { h, mount } from "./api.js";
import { closed, pathChart } from "./charts.js";

/** Parse "x, y" lines into [[x, y], ...] (metres); throws with the line that failed. */
export function parseCorners(text) {
  return text.split("\n").map((l) => l.trim()).filter(Boolean).map((line, i) => {
    const parts = line.split(/[,;\s]+/).map(Number);
    if (parts.length !== 2 || parts.some((v) => !Number.isFinite(v))) throw new Error(`corner ${i + 1}: write "x, y" in metres, e.g. 0.45, -0.1`);
    return parts;
  });
}

function cross(o, a, b) {
  return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

function segmentsCross(p, q, r, s) {
  const d1 = cross(r, s, p), d2 = cross(r, s, q), d3 = cross(p, q, r), d4 = cross(p, q, s);
  if ((d1 > 0) !== (d2 > 0) && (d3 > 0) !== (d4 > 0) && d1 && d2 && d3 && d4) return true;
  const on = (a, b, c, d) => d === 0 && Math.min(a[0], b[0]) <= c[0] && c[0] <= Math.max(a[0], b[0]) && Math.min(a[1], b[1]) <= c[1] && c[1] <= Math.max(a[1], b[1]);
  return on(r, s, p, d1) || on(r, s, q, d2) || on(p, q, r, d3) || on(p, q, s, d4);
}

/** The first two crossing sides [i, j] (side i runs corner i -> i+1, 0-based), or null. */
export function crossingSides(corners) {
  const n = corners.length;
  for (let i = 0; i < n; i++) {
    for (let j = i + 2; j < n; j++) {
      if (i === 0 && j === n - 1) continue;
      if (segmentsCross(corners[i], corners[(i + 1) % n], corners[j], corners[(j + 1) % n])) return [i, j];
    }
  }
  return null;
}

const side = (i, n) => `${i + 1}–${((i + 1) % n) + 1}`;

/** What is wrong with the outline, in plain words (null when nothing is). */
export function polygonProblem(corners, box) {
  const out = corners.findIndex(([x, y]) => x < box.x[0] || x > box.x[1] || y < box.y[0] || y > box.y[1]);
  if (out >= 0) return `Corner ${out + 1} is outside the workspace (x ${box.x.join("–")} m, y ${box.y.join("–")} m).`;
  if (corners.length < 3) return `Add ${3 - corners.length} more corner(s): a task needs at least 3.`;
  const crossing = crossingSides(corners);
  if (crossing) return `Sides ${side(crossing[0], corners.length)} and ${side(crossing[1], corners.length)} cross each other: the path must not cross itself. Drag a corner or undo.`;
  return null;
}

function format(corners) {
  return corners.map(([x, y]) => `${x.toFixed(3)}, ${y.toFixed(3)}`).join("\n");
}

function safeParse(text) {
  try { return parseCorners(text); } catch { return null; }
}

/** The editor beside `textarea`; returns its element. `box`: the workspace {x, y} [m]. */
export function polygonEditor(textarea, box) {
  const state = { selected: -1, undo: [], drag: null, pressed: null, lastCorner: null };
  const plot = h("div", { class: "polygon-plot", title: "Click to add a corner; drag a corner to move it" });
  const message = h("p", { class: "polygon-message", role: "status", "aria-live": "polite", id: "polygon-message" });
  const undo = h("button", { type: "button", id: "polygon-undo" }, "Undo");
  const remove = h("button", { type: "button", id: "polygon-remove" }, "Remove selected corner");
  const clear = h("button", { type: "button", id: "polygon-clear" }, "Clear");
  const corners = () => safeParse(textarea.value) || [];
  const commit = (list) => {
    state.undo.push(textarea.value);
    textarea.value = format(list);
    draw();
  };
  const draw = () => {
    const list = safeParse(textarea.value);
    const problem = list === null ? "Each line needs \"x, y\" in metres, e.g. 0.45, -0.10." : polygonProblem(list, box);
    message.textContent = problem || `${list.length} corners: the patient traces them in this order and back to corner 1.`;
    message.classList.toggle("error-text", Boolean(problem));
    undo.disabled = !state.undo.length;
    remove.disabled = !(list && state.selected >= 0 && state.selected < list.length);
    mount(plot, chart(list || [], box, state.selected));
  };
  const toTask = (ev) => {
    const svg = plot.querySelector("svg");
    const pt = svg.createSVGPoint();
    pt.x = ev.clientX; pt.y = ev.clientY;
    const p = pt.matrixTransform(svg.getScreenCTM().inverse());
    return svg.toTask(p.x, p.y);
  };
  const inside = ([x, y]) => x >= box.x[0] && x <= box.x[1] && y >= box.y[0] && y <= box.y[1];
  const clamp = ([x, y]) => [Math.min(box.x[1], Math.max(box.x[0], x)), Math.min(box.y[1], Math.max(box.y[0], y))];
  plot.addEventListener("pointerdown", (ev) => {
    const index = Number(ev.target.dataset && ev.target.dataset.corner);
    if (!Number.isInteger(index) || ev.target.dataset.corner === undefined) { state.lastCorner = null; return; }
    ev.preventDefault();
    state.selected = index;
    state.pressed = index; // the click that follows is captured by the plot: not a new corner
    state.lastCorner = index;
    state.drag = { index, before: textarea.value, moved: false };
    plot.setPointerCapture(ev.pointerId);
    for (const dot of plot.querySelectorAll("circle.corner")) {  // in place: a double-click
      dot.setAttribute("fill", Number(dot.dataset.corner) === index ? "#c62828" : "#1e5ae6"); // must land on the same circle
    }
    remove.disabled = false;
  });
  plot.addEventListener("pointermove", (ev) => {
    if (!state.drag) return;
    const list = corners();
    list[state.drag.index] = clamp(toTask(ev));
    state.drag.moved = true;
    textarea.value = format(list);
    draw();
  });
  const endDrag = () => {
    if (!state.drag) return; // a plain click: leave the drawing alone (it adds the corner)
    const moved = state.drag.moved;
    if (moved) state.undo.push(state.drag.before);
    state.drag = null;
    if (moved) draw();
  };
  plot.addEventListener("pointerup", endDrag);
  plot.addEventListener("pointercancel", endDrag);
  plot.addEventListener("click", (ev) => {
    if (state.pressed !== null) { state.pressed = null; return; } // the press was on a corner
    const point = toTask(ev);
    if (!inside(point)) return;
    state.selected = -1;
    commit([...corners(), point]);
  });
  plot.addEventListener("dblclick", () => {
    const index = state.lastCorner;
    if (index === null) return;
    state.selected = -1;
    state.lastCorner = null;
    commit(corners().filter((_, i) => i !== index));
  });
  undo.addEventListener("click", () => {
    if (!state.undo.length) return;
    textarea.value = state.undo.pop();
    state.selected = -1;
    draw();
  });
  remove.addEventListener("click", () => {
    const index = state.selected;
    state.selected = -1;
    commit(corners().filter((_, i) => i !== index));
  });
  clear.addEventListener("click", () => { state.selected = -1; commit([]); });
  plot.tabIndex = 0;
  plot.addEventListener("keydown", (ev) => {
    if ((ev.key === "Delete" || ev.key === "Backspace") && state.selected >= 0) { ev.preventDefault(); remove.click(); }
    if (ev.key === "z" && (ev.ctrlKey || ev.metaKey)) { ev.preventDefault(); undo.click(); }
  });
  textarea.addEventListener("input", () => { state.selected = -1; draw(); });
  draw();
  return h("div", { class: "polygon-editor" },
    plot, message, h("div", { class: "row" }, undo, remove, clear),
    h("p", { class: "hint" }, "Click to add a corner · drag a corner to move it · double-click a corner (or select it and press Delete) to remove it · Ctrl+Z undoes."));
}

function chart(corners, box, selected) {
  const svg = pathChart({
    title: "Custom task (top view)",
    box,
    paths: [{ label: "task (closed)", color: "#111", points: closed(corners), width: 2 }],
    markerLegend: { label: "corners", color: "#1e5ae6" },
    markers: corners.map(([x, y], i) => ({ x, y, color: i === selected ? "#c62828" : "#1e5ae6", label: `corner ${i + 1} (drag to move)`, r: 9 })),
  });
  svg.querySelectorAll("circle.marker").forEach((dot, i) => {
    dot.dataset.corner = String(i);
    dot.classList.add("corner");
  });
  corners.forEach(([x, y], i) => {
    const dot = svg.querySelectorAll("circle.marker")[i];
    const text = document.createElementNS("http://www.w3.org/2000/svg", "text");
    text.setAttribute("x", dot.getAttribute("cx"));
    text.setAttribute("y", String(Number(dot.getAttribute("cy")) + 4));
    text.setAttribute("text-anchor", "middle");
    text.setAttribute("class", "corner-label");
    text.textContent = String(i + 1);
    svg.append(text);
  });
  return svg;
}
