// #/new: create (and start) a session, including a custom polygon task drawn on the workspace.

import { api, h, mount } from "./api.js";
import { closed, pathChart } from "./charts.js";

let catalog = null;
export async function tasks() {
  catalog = catalog || (await api("/app/tasks.json"));
  return catalog;
}

const METHOD_HELP = {
  proposed: "The paper's method: via-points from your pushes (> 10 N) reshape the next reference.",
  baseline1: "Variable impedance on the desired motion (stiffness from the tracking error).",
  baseline2: "Patient arm compliant; your force is transmitted directly to the patient.",
  reproduced: "Your fitted skill model places the via-points; no therapist is needed.",
};

function radios(name, options, checked) {
  return h("div", { class: "inline", role: "radiogroup" }, options.map(([value, text]) =>
    h("label", {}, h("input", { type: "radio", name, value, checked: value === checked }), text)));
}

function radioValue(form, name) {
  const el = form.querySelector(`input[name="${name}"]:checked`);
  return el ? el.value : null;
}

/** Parse "x, y" lines into [[x, y], ...] (metres); throws with the line that failed. */
export function parseCorners(text) {
  return text.split("\n").map((l) => l.trim()).filter(Boolean).map((line, i) => {
    const parts = line.split(/[,;\s]+/).map(Number);
    if (parts.length !== 2 || parts.some((v) => !Number.isFinite(v))) throw new Error(`corner ${i + 1}: write "x, y" in metres, e.g. 0.45, -0.1`);
    return parts;
  });
}

function polygonEditor(textarea, box) {
  const holder = h("div", { class: "polygon-editor", title: "Click to add a corner" });
  const draw = () => {
    let corners = [];
    try { corners = parseCorners(textarea.value); } catch { /* shown on submit */ }
    const svg = pathChart({
      title: "Custom task: click inside the workspace to add corners",
      box,
      paths: [{ label: "task (closed)", color: "#111", points: closed(corners), width: 2 }],
      markers: corners.map(([x, y], i) => ({ x, y, color: "#1e5ae6", label: `corner ${i + 1}`, r: 5 })),
    });
    svg.addEventListener("click", (ev) => {
      const pt = svg.createSVGPoint();
      pt.x = ev.clientX; pt.y = ev.clientY;
      const p = pt.matrixTransform(svg.getScreenCTM().inverse());
      const [x, y] = svg.toTask(p.x, p.y);
      if (x < box.x[0] || x > box.x[1] || y < box.y[0] || y > box.y[1]) return;
      textarea.value = `${textarea.value.trim()}\n${x.toFixed(3)}, ${y.toFixed(3)}`.trim();
      draw();
    });
    mount(holder, svg);
  };
  textarea.addEventListener("input", draw);
  draw();
  return holder;
}

function field(id, text, input, hint) {
  return h("div", {}, h("label", { for: id }, text), input, hint ? h("p", { class: "hint" }, hint) : null);
}

function taskFromForm(form, corners, duration) {
  const kind = radioValue(form, "task");
  if (kind !== "custom") return kind;
  const list = parseCorners(corners.value);
  if (list.length < 3) throw new Error("a custom task needs at least 3 corners");
  return { corners: list, duration: Number(duration.value) };
}

export async function newSessionView(el, r) {
  const [cat, patients, skills] = await Promise.all([tasks(), api("/api/patients?limit=200"), api("/api/skills?limit=200")]);
  if (!patients.items.length) {
    mount(el, h("div", { class: "card" }, h("h2", {}, "New session"), h("div", { class: "empty" }, "Add a patient first under ", h("a", { href: "#/patients" }, "Patients"), ".")));
    return;
  }
  const p = r.params;
  const patient = h("select", { id: "f-patient" }, patients.items.map((x) => h("option", { value: x.id, selected: String(x.id) === p.get("patient") }, x.code)));
  const method = h("select", { id: "f-method" }, Object.keys(METHOD_HELP).map((m) => h("option", { value: m, selected: m === (p.get("method") || "proposed") }, m)));
  const methodHelp = h("p", { class: "hint" });
  const skill = h("select", { id: "f-skill" }, skills.items.length
    ? skills.items.map((s) => h("option", { value: s.id, selected: String(s.id) === p.get("skill") }, `#${s.id} ${s.name || ""} (${typeof s.task === "string" ? s.task : "custom polygon"})`))
    : h("option", { value: "" }, "no skill models yet: fit one under Skill models"));
  const skillBox = field("f-skill", "Skill model", skill, "Only for 'reproduced'; it must be fitted for the same task.");
  const corners = h("textarea", { id: "f-corners", rows: 5, "aria-describedby": "corners-hint" });
  const duration = h("input", { id: "f-duration", type: "number", min: cat.duration.min, max: cat.duration.max, step: 0.5, value: cat.duration.default });
  const customBox = h("div", { class: "grid2" },
    h("div", {}, field("f-corners", "Corners (x, y per line) [m]", corners), h("p", { id: "corners-hint", class: "hint" }, `Workspace: x ${cat.workspace.x.join("–")} m, y ${cat.workspace.y.join("–")} m; ${cat.corners.min}–${cat.corners.max} corners, traced once and closed.`),
      field("f-duration", "Duration of one trace [s]", duration)),
    polygonEditor(corners, cat.workspace));
  const preset = p.get("task");
  if (preset && preset.startsWith("{")) {
    const t = JSON.parse(preset);
    corners.value = t.corners.map((c) => c.join(", ")).join("\n");
    duration.value = t.duration;
    corners.dispatchEvent(new Event("input"));
  }
  const iterations = h("input", { id: "f-iterations", type: "number", min: 1, max: 50, value: 3 });
  const episodes = h("input", { id: "f-episodes", type: "number", min: 1, max: 20, value: 5 });
  const error = h("p", { class: "error-text", role: "alert", id: "form-error" });
  const form = h("form", { class: "card", "aria-labelledby": "new-title", id: "new-session" },
    h("h2", { id: "new-title" }, "New session"),
    h("div", { class: "grid3" }, field("f-patient", "Patient", patient),
      h("div", {}, field("f-method", "Method", method), methodHelp),
      h("fieldset", {}, h("legend", {}, "Stage"), radios("stage", [["1", "1 (red band, lower resistance)"], ["2", "2 (blue band, higher)"]], "1"))),
    h("fieldset", {}, h("legend", {}, "Task"),
      radios("task", [["triangle", "triangle"], ["rectangle", "rectangle"], ["custom", "custom polygon"]], preset ? (preset.startsWith("{") ? "custom" : preset) : "triangle"),
      customBox),
    h("div", { class: "grid3" },
      h("fieldset", {}, h("legend", {}, "Patient side"), radios("patient-kind", [["simulated", "simulated"], ["browser", "browser (a person drags)"]], "simulated")),
      h("fieldset", {}, h("legend", {}, "Therapist side"), radios("therapist-kind", [["simulated", "simulated"], ["browser", "browser (you drag)"], ["none", "none"]], "simulated")),
      skillBox),
    h("div", { class: "grid3" }, field("f-iterations", "Iterations", iterations), field("f-episodes", "Episodes per iteration", episodes),
      h("fieldset", {}, h("legend", {}, "Pace"), radios("pace", [["realtime", "real time"], ["fast", "fast (simulation only)"]], "realtime"))),
    error,
    h("div", { class: "row" }, h("button", { type: "submit", class: "primary", value: "start", id: "create-start" }, "Create and start"),
      h("button", { type: "submit", value: "create", id: "create-only" }, "Create only")));
  const sync = () => {
    const m = method.value;
    methodHelp.textContent = METHOD_HELP[m];
    skillBox.classList.toggle("hidden", m !== "reproduced");
    customBox.classList.toggle("hidden", radioValue(form, "task") !== "custom");
    if (m === "reproduced") form.querySelector('input[name="therapist-kind"][value="none"]').checked = true;
  };
  form.addEventListener("change", sync);
  sync();
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    try {
      const body = {
        patient_id: Number(patient.value), task: taskFromForm(form, corners, duration), method: method.value,
        stage: Number(radioValue(form, "stage")), patient: { kind: radioValue(form, "patient-kind") },
        therapist: { kind: radioValue(form, "therapist-kind") }, iterations: Number(iterations.value),
        episodes: Number(episodes.value), pace: radioValue(form, "pace"),
        ...(method.value === "reproduced" && skill.value ? { skill_id: Number(skill.value) } : {}),
      };
      const created = await api("/api/sessions", { method: "POST", json: body });
      if (ev.submitter && ev.submitter.value === "start") await api(`/api/sessions/${created.id}/start`, { method: "POST" });
      location.hash = `#/session/${created.id}`;
    } catch (err) {
      error.textContent = err.message;
    }
  });
  mount(el, form);
}
