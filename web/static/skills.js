// #/skills: fit a skill model (PLS: iteration state -> via-points) from completed 'proposed'
// sessions of one task, list the models, and use one for a new patient's 'reproduced' session.

import { api, h, mount } from "./api.js";

function taskName(task) {
  return typeof task === "string" ? task : `custom polygon (${task.corners.length} corners)`;
}

function taskKey(task) {
  return typeof task === "string" ? task : JSON.stringify(task);
}

function skillRow(skill, patients) {
  const patient = h("select", { "aria-label": `patient for skill ${skill.id}` }, patients.map((p) => h("option", { value: p.id }, p.code)));
  const use = h("button", { type: "button", class: "primary" }, "New 'reproduced' session");
  use.addEventListener("click", () => {
    const task = encodeURIComponent(typeof skill.task === "string" ? skill.task : JSON.stringify(skill.task));
    location.hash = `#/new?method=reproduced&skill=${skill.id}&patient=${patient.value}&task=${task}`;
  });
  return h("tr", { "data-skill": skill.id },
    h("td", {}, `#${skill.id}`), h("td", {}, skill.name || h("span", { class: "muted" }, "unnamed")),
    h("td", {}, taskName(skill.task)), h("td", {}, skill.source_session_ids.map((id) => `#${id}`).join(", ")),
    h("td", {}, patients.length ? h("div", { class: "row" }, patient, use) : h("span", { class: "muted" }, "add a patient first")));
}

export async function skillsView(el) {
  const [skills, sessions, patients] = await Promise.all([
    api("/api/skills?limit=200"), api("/api/sessions?status=completed&limit=200"), api("/api/patients?limit=200"),
  ]);
  const eligible = sessions.items.filter((s) => s.method === "proposed");
  const byTask = new Map();
  for (const s of eligible) {
    const key = taskKey(s.task);
    if (!byTask.has(key)) byTask.set(key, { task: s.task, sessions: [] });
    byTask.get(key).sessions.push(s);
  }
  const error = h("p", { class: "error-text", role: "alert" });
  const name = h("input", { id: "skill-name", placeholder: "e.g. triangle, March cohort" });
  const task = h("select", { id: "skill-task" }, [...byTask.entries()].map(([key, v]) => h("option", { value: key }, `${taskName(v.task)} · ${v.sessions.length} session(s)`)));
  const form = h("form", { class: "card", "aria-labelledby": "fit-title" }, h("h2", { id: "fit-title" }, "Fit a skill model"),
    h("p", { class: "hint" }, "Learns where you place via-points from your completed 'proposed' sessions of one task, so a later patient can be treated without a therapist ('reproduced')."),
    byTask.size
      ? h("div", { class: "grid2" }, h("div", {}, h("label", { for: "skill-task" }, "Task (completed proposed sessions)"), task),
          h("div", {}, h("label", { for: "skill-name" }, "Name (optional)"), name))
      : h("div", { class: "empty" }, "No completed 'proposed' sessions yet: run one to the end, then fit a model here."),
    error, byTask.size ? h("div", { class: "row" }, h("button", { type: "submit", class: "primary" }, "Fit skill model")) : null);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    const chosen = byTask.get(task.value);
    try {
      await api("/api/skills", { method: "POST", json: { task: chosen.task, ...(name.value.trim() ? { name: name.value.trim() } : {}) } });
      await skillsView(el);
    } catch (err) {
      error.textContent = err.message;
    }
  });
  const list = skills.items.length
    ? h("table", {}, h("thead", {}, h("tr", {}, ...["Model", "Name", "Task", "Fitted from", "Use for a patient"].map((t) => h("th", {}, t)))),
        h("tbody", {}, skills.items.map((s) => skillRow(s, patients.items))))
    : h("div", { class: "empty" }, "No skill models yet.");
  mount(el, h("section", { class: "card", "aria-labelledby": "skills-title" }, h("h2", { id: "skills-title" }, "Skill models"), list), form);
}
