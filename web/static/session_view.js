// #/session/<id>: status and lifecycle buttons, live state, the embedded therapist 3D view,
// M1/M2/key-point error per iteration (mean ± SD over episodes), iteration overlays with
// their via-points, and the downloads (CSV, NPZ per episode; FHIR bundle).

import { api, fmt, h, liveState, mount, progressText, progressValue, statusBadge } from "./api.js";
import { bandPolygon, closed, lineChart, pathChart } from "./charts.js";
import { tasks } from "./forms.js";
import { banner } from "./shell.js";

const ACTIONS = [
  ["start", "Start", "primary"], ["pause", "Pause", "warn"], ["resume", "Resume", "primary"],
  ["stop", "Stop", ""], ["estop", "EMERGENCY STOP", "danger"],
];
const LIVE_TEXT = { live: "live", polling: "live link unavailable: updating every second", reconnecting: "reconnecting…", offline: "offline", expired: "your log-in expired: reload the page and log in again" };
const VIEWER_KEY = "telerehab.viewer";

function corners(task, cat) {
  return typeof task === "string" ? cat.named[task] || [] : task.corners;
}

function describe(s) {
  const task = typeof s.task === "string" ? s.task : `custom polygon (${s.task.corners.length} corners, ${s.task.duration} s)`;
  return `${s.method} · stage ${s.stage} · ${task} · patient ${s.patient.kind} · therapist ${s.therapist.kind} · ${s.iterations} × ${s.episodes} episodes · ${s.pace}`;
}

function header(s, onAction) {
  const buttons = ACTIONS.map(([action, text, cls]) => h("button", {
    type: "button", class: cls, "data-action": action, disabled: !s.allowed_actions.includes(action),
    onclick: () => onAction(action),
  }, text));
  return h("section", { class: "card", "aria-labelledby": "session-title" },
    h("div", { class: "row" }, h("h2", { id: "session-title" }, `Session #${s.id} · ${s.patient_code}`), statusBadge(s.status)),
    h("p", { class: "muted" }, describe(s)),
    h("progress", { max: 1, value: progressValue(s), id: "session-progress", "aria-label": "session progress" }),
    h("p", { class: "big", id: "progress-text" }, progressText(s)),
    s.status_reason ? h("p", { class: "error-text" }, s.status_reason) : null,
    h("div", { class: "row" }, buttons));
}

function viewerCard(s) {
  const live = ["running", "paused"].includes(s.status);
  if (!live) {
    return h("section", { class: "card" }, h("h2", {}, "3D view"), h("div", { class: "empty" },
      s.status === "created" ? "The 3D views open when you start the session." : `The session is ${s.status}; its 3D views are closed. The plots below keep its results.`));
  }
  const shown = localStorage.getItem(VIEWER_KEY) !== "off";
  const toggle = h("button", { type: "button", id: "toggle-viewer" }, shown ? "Hide 3D view" : "Show 3D view");
  toggle.addEventListener("click", () => {
    localStorage.setItem(VIEWER_KEY, shown ? "off" : "on");
    document.dispatchEvent(new Event("viewer-toggle"));
  });
  const help = s.therapist.kind === "browser"
    ? "Press and drag the purple ball on the therapist arm to push; release to stop. Your force is applied only while fresh (0.25 s) and never above 30 N."
    : "The therapist side is simulated: watch, pause or stop from here.";
  return h("section", { class: "card", "aria-labelledby": "viewer-title" },
    h("div", { class: "row" }, h("h2", { id: "viewer-title" }, "Therapist view"), h("span", { class: "spacer" }), toggle,
      h("a", { class: "button", href: `/viz/${s.id}/therapist/`, target: "_blank", rel: "noopener" }, "Open in a new tab"),
      h("a", { class: "button", href: `/viz/${s.id}/patient/`, target: "_blank", rel: "noopener" }, "Patient's view")),
    h("p", { class: "hint" }, help),
    shown ? h("iframe", { class: "viewer", id: "therapist-view", src: `/viz/${s.id}/therapist/`, title: `3D therapist view of session ${s.id}` }) : null);
}

function liveCard() {
  return h("section", { class: "card", "aria-labelledby": "live-title" },
    h("div", { class: "row" }, h("h2", { id: "live-title" }, "Live state"), h("span", { id: "live-link", class: "badge" }, "connecting…")),
    h("div", { class: "grid3", id: "live-values" }, h("p", { class: "muted" }, "No live data: the session is not running.")));
}

function showLive(state) {
  const el = document.getElementById("live-values");
  if (!el || !state || state.live === false || state.time === undefined) return;
  const n = (v) => Math.hypot(v[0], v[1]);
  const ended = !["running", "paused"].includes(state.status);
  mount(el,
    ended ? h("p", { class: "muted" }, `The session is ${state.status}; this is its last live sample.`) : null,
    h("div", {}, h("div", { class: "muted" }, "phase · time"), h("div", { class: "big", id: "live-phase" }, `${state.phase} · ${fmt(state.time, 1)} s`)),
    h("div", {}, h("div", { class: "muted" }, "therapist force"), h("div", { class: "big", id: "live-therapist-force" }, `${fmt(n(state.therapist_force), 1)} N`)),
    h("div", {}, h("div", { class: "muted" }, "robot corrective force"), h("div", { class: "big" }, `${fmt(n(state.corrective_force), 1)} N`)));
}

function metricSeries(rows, key, color, label) {
  return { label, color, points: rows.map((r) => ({ x: r.index + 1, y: r[`${key}_mean`], sd: r[`${key}_sd`] })) };
}

function metricsCard(metrics) {
  const rows = metrics.iterations;
  const table = rows.length
    ? h("table", {}, h("thead", {}, h("tr", {}, ...["Iteration", "Episodes", "M1 [N]", "M2 (SPARC)", "key-point error [m]"].map((t) => h("th", {}, t)))),
        h("tbody", {}, rows.map((r) => h("tr", { "data-iteration": r.index }, h("td", {}, r.index + 1), h("td", {}, r.n_episodes),
          h("td", {}, `${fmt(r.M1_mean)} ± ${fmt(r.M1_sd)}`), h("td", {}, `${fmt(r.M2_mean)} ± ${fmt(r.M2_sd)}`),
          h("td", {}, `${fmt(r.keypoint_error_mean, 4)} ± ${fmt(r.keypoint_error_sd, 4)}`)))))
    : h("div", { class: "empty" }, "No episodes stored yet: metrics appear when the first episode ends.");
  return h("section", { class: "card", "aria-labelledby": "metrics-title", id: "metrics" },
    h("h2", { id: "metrics-title" }, "Metrics per iteration (mean ± SD over episodes)"),
    h("div", { class: "grid3" },
      lineChart({ title: "M1: corrective force", xLabel: "iteration", yLabel: "N", integerX: true, series: [metricSeries(rows, "M1", "#1e5ae6", "M1")] }),
      lineChart({ title: "M2: smoothness (SPARC)", xLabel: "iteration", yLabel: "SPARC", integerX: true, series: [metricSeries(rows, "M2", "#1e9e46", "M2")] }),
      lineChart({ title: "Key-point error", xLabel: "iteration", yLabel: "m", integerX: true, series: [metricSeries(rows, "keypoint_error", "#9645c8", "key-point error")] })),
    table);
}

function overlayChart(it, s, cat) {
  const ref = it.reference || {};
  const mean = it.gmr_mean || [];
  const sd = (it.gmr_cov || []).map((c) => [Math.sqrt(Math.max(c[0][0], 0)), Math.sqrt(Math.max(c[1][1], 0))]);
  const paths = [
    mean.length ? { label: "GMR ±2 SD", fill: "#1e9e46", opacity: 0.18, points: bandPolygon(mean, sd) } : null,
    { label: "x_e desired", color: "#111", points: closed(corners(s.task, cat)), width: 2 },
    { label: "x_r used", color: "#1e5ae6", points: ref.x_used, dash: "5 4", width: 2 },
    { label: "next x_r", color: "#7fa3f5", points: ref.x, width: 2 },
    mean.length ? { label: "GMR mean", color: "#1e9e46", points: mean, width: 2 } : null,
  ].filter(Boolean);
  const markers = (it.via_points || []).map((v) => ({ x: v.x[0], y: v.x[1], color: "#dc1e1e", label: `via-point t = ${fmt(v.t)} s (${v.source})` }));
  return pathChart({ title: `Iteration ${it.index + 1}: paths and via-points`, box: cat.workspace, paths, markers });
}

function viaTable(it) {
  const vias = it.via_points || [];
  if (!vias.length) return h("p", { class: "muted" }, "No via-points in this iteration.");
  return h("table", { class: "via-points" }, h("thead", {}, h("tr", {}, ...["t [s]", "x [m]", "y [m]", "source"].map((t) => h("th", {}, t)))),
    h("tbody", {}, vias.map((v) => h("tr", {}, h("td", {}, fmt(v.t)), h("td", {}, fmt(v.x[0], 3)), h("td", {}, fmt(v.x[1], 3)), h("td", {}, v.source)))));
}

async function iterationsCard(s, cat) {
  const list = await api(`/api/sessions/${s.id}/iterations`);
  const body = h("div", { id: "overlay" });
  const card = h("section", { class: "card", "aria-labelledby": "iter-title" }, h("h2", { id: "iter-title" }, "Iteration overlays"));
  if (!list.items.length) {
    card.append(h("div", { class: "empty" }, "Each iteration's paths, preference model and via-points appear here when the iteration ends."));
    return card;
  }
  const show = async (index) => {
    const it = await api(`/api/sessions/${s.id}/iterations/${index}?max_points=300`);
    mount(body, h("div", { class: "grid2" }, overlayChart(it, s, cat), h("div", {}, h("h3", {}, "Via-points"), viaTable(it))));
  };
  card.append(h("div", { class: "row", role: "group", "aria-label": "choose an iteration" },
    list.items.map((it) => h("button", { type: "button", "data-iteration": it.index, onclick: () => show(it.index) }, `Iteration ${it.index + 1} (${it.via_point_count} via)`))), body);
  await show(list.items[list.items.length - 1].index);
  return card;
}

function downloadsCard(s, metrics) {
  const eps = metrics.iterations.flatMap((r) => r.episodes);
  const base = `/api/sessions/${s.id}`;
  return h("section", { class: "card", "aria-labelledby": "dl-title" }, h("h2", { id: "dl-title" }, "Downloads"),
    h("p", {}, h("a", { class: "button", href: `${base}/export?format=fhir`, download: `session${s.id}-fhir.json`, id: "fhir-link" }, "FHIR bundle (all metrics)")),
    eps.length
      ? h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Episode"), h("th", {}, "Samples"), h("th", {}, "Record"))),
          h("tbody", {}, eps.map((e) => h("tr", {}, h("td", {}, `iteration ${e.iteration + 1}, episode ${e.index + 1}`), h("td", {}, e.n_samples),
            h("td", {}, h("a", { href: `${base}/iterations/${e.iteration}/episodes/${e.index}/record?format=csv`, download: true }, "CSV"), " · ",
              h("a", { href: `${base}/iterations/${e.iteration}/episodes/${e.index}/record?format=npz`, download: true }, "NPZ"))))))
      : h("div", { class: "empty" }, "Episode records (1 kHz, CSV or NPZ) appear here as episodes finish."));
}

export async function sessionView(el, r) {
  const id = Number(r.id);
  const cat = await tasks();
  let last = "";
  let lastViewer = "";
  let stopLive = null;
  let drawing = false;
  const draw = async () => {
    if (drawing) return; // a slow draw (busy CPU) must not overlap the next one
    drawing = true;
    try {
      await drawOnce();
    } finally {
      drawing = false;
    }
  };
  const drawOnce = async () => {
    const s = await api(`/api/sessions/${id}`);
    const metrics = await api(`/api/sessions/${id}/metrics`);
    const key = JSON.stringify([s.status, s.iteration, s.episode, metrics.iterations.map((x) => x.n_episodes), s.allowed_actions]);
    const viewer = JSON.stringify([["running", "paused"].includes(s.status), localStorage.getItem(VIEWER_KEY)]);
    if (key === last && viewer === lastViewer) return;
    last = key;
    const act = async (action) => {
      if (action === "stop" && !confirm("End this session now? Stored episodes are kept.")) return;
      try {
        await api(`/api/sessions/${id}/${action}`, { method: "POST" });
      } catch (err) {
        banner(`Could not ${action}: ${err.message}`, "error");
      }
      last = "";
      await draw();
    };
    const parts = {
      header: header(s, act), live: liveCard(), metrics: metricsCard(metrics),
      iterations: await iterationsCard(s, cat), downloads: downloadsCard(s, metrics),
    };
    if (viewer !== lastViewer || !document.getElementById("viewer-slot")) {
      // only when the view opens, closes or is toggled: pausing must not reload the 3D view
      lastViewer = viewer;
      mount(el, h("div", { id: "header-slot" }), h("div", { id: "viewer-slot" }, viewerCard(s)), h("div", { id: "live-slot" }), h("div", { id: "data-slot" }));
    }
    mount(document.getElementById("header-slot"), parts.header);
    mount(document.getElementById("live-slot"), parts.live);
    mount(document.getElementById("data-slot"), parts.metrics, parts.iterations, parts.downloads);
  };
  await draw();
  let lastState = null;
  let link = "connecting…";
  const showLink = () => {
    const badge = document.getElementById("live-link");
    if (badge) badge.textContent = link;
  };
  stopLive = liveState(id, (state) => {
    lastState = state;
    showLive(state);
  }, (how) => {
    link = LIVE_TEXT[how] || how;
    showLink();
  });
  const refresh = () => draw().then(() => { showLive(lastState); showLink(); }).catch(() => {});
  const timer = setInterval(refresh, 2000);
  const onToggle = () => { lastViewer = ""; refresh(); };
  document.addEventListener("viewer-toggle", onToggle);
  return () => {
    clearInterval(timer);
    if (stopLive) stopLive();
    document.removeEventListener("viewer-toggle", onToggle);
  };
}
