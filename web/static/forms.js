// #/new: create (and start) a session, including a custom polygon task drawn on the workspace.

import { api, h, mount } from "./api.js";
import { parseCorners, polygonEditor, polygonProblem } from "./polygon.js";
import { METHOD_LABELS, cleanError } from "./words.js";

let catalog = null;
export async function tasks() {
  catalog = catalog || (await api("/app/tasks.json"));
  return catalog;
}

const METHOD_HELP = {
  proposed: "Your pushes over 10 N become corrections that reshape the next block's guided path.",
  baseline1: "Variable stiffness along the set path (the stiffness follows the tracking error).",
  baseline2: "The patient's arm is compliant; your force is passed straight to the patient.",
  reproduced: "Your saved skill model places the corrections; no therapist is needed.",
};

function radios(name, options, checked) {
  return h("div", { class: "inline", role: "radiogroup" }, options.map(([value, text]) =>
    h("label", {}, h("input", { type: "radio", name, value, checked: value === checked }), text)));
}

function radioValue(form, name) {
  const el = form.querySelector(`input[name="${name}"]:checked`);
  return el ? el.value : null;
}

function field(id, text, input, hint) {
  return h("div", {}, h("label", { for: id }, text), input, hint ? h("p", { class: "hint" }, hint) : null);
}

function taskFromForm(form, corners, duration, box) {
  const kind = radioValue(form, "task");
  if (kind !== "custom") return kind;
  const list = parseCorners(corners.value);
  const problem = polygonProblem(list, box);
  if (problem) throw new Error(problem);
  return { corners: list, duration: Number(duration.value) };
}

const FIELD_NAMES = {
  patient_id: ["Patient", null], task: ["Task", null], corners: ["Corners", null], duration: ["Duration", null],
  iterations: ["Blocks", null], episodes: ["Repetitions per block", null], skill_id: ["Skill model", null],
};

/** Never block a submit silently: say which visible field is wrong, in the form. */
function reportInvalid(form, error) {
  form.addEventListener("invalid", (ev) => {
    const el = ev.target;
    const label = form.querySelector(`label[for="${el.id}"]`);
    error.textContent = `${label ? label.textContent : el.name || "A field"}: ${el.validationMessage}`;
  }, true);
}

export async function newSessionView(el, r) {
  const [cat, patients, skills] = await Promise.all([tasks(), api("/api/patients?limit=200"), api("/api/skills?limit=200")]);
  if (!patients.items.length) {
    mount(el, h("div", { class: "card" }, h("h2", {}, "New session"), h("div", { class: "empty" }, "Add a patient first under ", h("a", { href: "#/patients" }, "Patients"), ".")));
    return;
  }
  const p = r.params;
  const patient = h("select", { id: "f-patient" }, patients.items.map((x) => h("option", { value: x.id, selected: String(x.id) === p.get("patient") }, x.code)));
  const method = h("select", { id: "f-method" }, Object.keys(METHOD_HELP).map((m) => h("option", { value: m, selected: m === (p.get("method") || "proposed") }, METHOD_LABELS[m])));
  const methodHelp = h("p", { class: "hint" });
  const skill = h("select", { id: "f-skill" }, skills.items.length
    ? skills.items.map((s) => h("option", { value: s.id, selected: String(s.id) === p.get("skill") }, `#${s.id} ${s.name || ""} (${typeof s.task === "string" ? s.task : "custom polygon"})`))
    : h("option", { value: "" }, "no skill models yet: fit one under Skill models"));
  const skillBox = field("f-skill", "Skill model", skill, "Only for 'reproduced' (your saved skill model); it must be fitted for the same task.");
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
  const blocksHint = "A block is a set of repetitions on one guided path; after each block the path adapts.";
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
    h("div", { class: "grid3" }, field("f-iterations", "Blocks", iterations, blocksHint), field("f-episodes", "Repetitions per block", episodes),
      h("fieldset", {}, h("legend", {}, "Pace"), radios("pace", [["realtime", "real time"], ["fast", "fast (simulation only)"]], "realtime"))),
    error,
    h("div", { class: "row" }, h("button", { type: "submit", class: "primary", value: "start", id: "create-start" }, "Create and start"),
      h("button", { type: "submit", value: "create", id: "create-only" }, "Create only")));
  const sync = () => {
    const m = method.value;
    methodHelp.textContent = METHOD_HELP[m];
    skillBox.classList.toggle("hidden", m !== "reproduced");
    const custom = radioValue(form, "task") === "custom";
    customBox.classList.toggle("hidden", !custom);
    for (const el of customBox.querySelectorAll("input, textarea")) el.disabled = !custom; // hidden fields never block a submit
    if (m === "reproduced") form.querySelector('input[name="therapist-kind"][value="none"]').checked = true;
  };
  form.addEventListener("change", sync);
  sync();
  reportInvalid(form, error);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    try {
      const body = {
        patient_id: Number(patient.value), task: taskFromForm(form, corners, duration, cat.workspace), method: method.value,
        stage: Number(radioValue(form, "stage")), patient: { kind: radioValue(form, "patient-kind") },
        therapist: { kind: radioValue(form, "therapist-kind") }, iterations: Number(iterations.value),
        episodes: Number(episodes.value), pace: radioValue(form, "pace"),
        ...(method.value === "reproduced" && skill.value ? { skill_id: Number(skill.value) } : {}),
      };
      const created = await api("/api/sessions", { method: "POST", json: body });
      if (ev.submitter && ev.submitter.value === "start") await api(`/api/sessions/${created.id}/start`, { method: "POST" });
      location.hash = `#/session/${created.id}`;
    } catch (err) {
      error.textContent = err.detail !== undefined ? cleanError(err.detail, err.body && err.body.errors, FIELD_NAMES) : err.message;
    }
  });
  mount(el, form);
}
