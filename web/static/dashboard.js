// The therapist dashboard: hash routes #/sessions, #/new, #/patients, #/skills, #/session/<id>.

import { api, h, mount, progressText, progressValue, statusBadge } from "./api.js";
import { banner, requireLogin, setupLinkIndicator, showAccount } from "./shell.js";
import { newSessionView } from "./forms.js";
import { sessionView } from "./session_view.js";
import { skillsView } from "./skills.js";

const main = document.getElementById("main");
let cleanup = null; // stops the current view's timers and sockets

function route() {
  const [path, query] = location.hash.replace(/^#\/?/, "").split("?");
  const [name, id] = path.split("/");
  return { name: name || "sessions", id, params: new URLSearchParams(query || "") };
}

async function render() {
  if (cleanup) cleanup();
  cleanup = null;
  banner(null);
  const r = route();
  for (const a of document.querySelectorAll("#nav a")) {
    if (a.dataset.route === r.name) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  const views = { sessions: sessionsView, new: newSessionView, patients: patientsView, skills: skillsView, session: sessionView };
  const view = views[r.name] || sessionsView;
  try {
    cleanup = (await view(main, r)) || null;
  } catch (err) {
    mount(main, h("div", { class: "card" }, h("h2", {}, "Something went wrong"), h("p", { class: "error-text" }, err.message)));
  }
  main.focus({ preventScroll: true });
}

// ------------------------------------------------------------------ sessions
function sessionRow(s) {
  const open = () => { location.hash = `#/session/${s.id}`; };
  return h("tr", { class: "clickable", "data-session": s.id, onclick: open },
    h("td", {}, h("a", { href: `#/session/${s.id}` }, `#${s.id}`)),
    h("td", {}, s.patient_code),
    h("td", {}, s.method, h("span", { class: "muted" }, ` · stage ${s.stage}`)),
    h("td", {}, statusBadge(s.status)),
    h("td", {}, h("progress", { max: 1, value: progressValue(s), "aria-label": `progress of session ${s.id}` }), h("div", { class: "hint" }, progressText(s))),
    h("td", { class: "muted" }, new Date(s.created_at).toLocaleString()));
}

async function sessionsView(el) {
  const table = h("tbody");
  const card = h("section", { class: "card", "aria-labelledby": "sessions-title" },
    h("div", { class: "row" }, h("h2", { id: "sessions-title" }, "Sessions"), h("span", { class: "spacer" }),
      h("a", { class: "button primary", href: "#/new" }, "New session")),
    h("table", {}, h("thead", {}, h("tr", {}, ...["Session", "Patient", "Method", "Status", "Progress", "Created"].map((t) => h("th", { scope: "col" }, t)))), table));
  mount(el, card);
  const refresh = async () => {
    try {
      const page = await api("/api/sessions?limit=100");
      if (!page.items.length) {
        mount(table, h("tr", {}, h("td", { colspan: 6 }, h("div", { class: "empty" },
          "No sessions yet. Add a patient under ", h("a", { href: "#/patients" }, "Patients"), ", then ", h("a", { href: "#/new" }, "create a session"), "."))));
      } else {
        mount(table, page.items.map(sessionRow));
      }
    } catch (err) {
      if (err.status) banner(err.message, "error");
    }
  };
  await refresh();
  const timer = setInterval(refresh, 2000);
  return () => clearInterval(timer);
}

// ------------------------------------------------------------------ patients
async function patientsView(el) {
  const list = h("tbody");
  const error = h("p", { class: "error-text", role: "alert" });
  // the server's rule (CODE_PATTERN), written so that Chromium's v-flag patterns accept it
  const code = h("input", { id: "patient-code", required: true, placeholder: "p-0042", pattern: "[A-Za-z0-9][A-Za-z0-9.\\-]{0,63}",
    title: "letters, digits, '.' and '-' (no spaces or '_'), starting with a letter or digit; at most 64" });
  const username = h("input", { id: "patient-username", placeholder: "optional: the patient's log-in name" });
  const form = h("form", { class: "card", "aria-labelledby": "new-patient" },
    h("h2", { id: "new-patient" }, "Add a patient"),
    h("p", { class: "hint" }, "Use a pseudonymous code, never a name. Linking a patient account lets the patient see their own sessions and the patient view."),
    h("div", { class: "grid2" },
      h("div", {}, h("label", { for: "patient-code" }, "Code"), code),
      h("div", {}, h("label", { for: "patient-username" }, "Patient account (optional)"), username)),
    error, h("div", { class: "row" }, h("button", { class: "primary", type: "submit" }, "Add patient")));
  const load = async () => {
    const page = await api("/api/patients?limit=200");
    mount(list, page.items.length
      ? page.items.map((p) => h("tr", { "data-patient": p.id }, h("td", {}, p.code), h("td", {}, p.username || h("span", { class: "muted" }, "not linked")),
          h("td", {}, h("a", { class: "button", href: `#/new?patient=${p.id}` }, "New session"))))
      : h("tr", {}, h("td", { colspan: 3 }, h("div", { class: "empty" }, "No patients yet: add the first one below."))));
  };
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    try {
      await api("/api/patients", { method: "POST", json: { code: code.value.trim(), ...(username.value.trim() ? { username: username.value.trim() } : {}) } });
      code.value = username.value = "";
      await load();
    } catch (err) {
      error.textContent = err.message;
    }
  });
  mount(el, h("section", { class: "card", "aria-labelledby": "patients-title" }, h("h2", { id: "patients-title" }, "Patients"),
    h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Code"), h("th", {}, "Account"), h("th", {}, ""))), list)), form);
  await load();
}

// ------------------------------------------------------------------ start
async function start() {
  setupLinkIndicator();
  const account = await requireLogin(main, { title: "Therapist log-in", hint: "Patients: log in here too; you are taken to your own page." });
  if (account.role === "patient") {
    location.replace("/app/patient");
    return;
  }
  if (account.role !== "therapist") {
    mount(main, h("div", { class: "card" }, h("h2", {}, "Administrator account"),
      h("p", {}, "Administrators manage accounts (POST /api/users, or the `telerehab users` command); they see no clinical data. Log in as a therapist to run sessions.")));
    showAccount(account, () => location.reload());
    return;
  }
  document.getElementById("nav").classList.remove("hidden");
  showAccount(account, () => location.reload());
  window.addEventListener("hashchange", render);
  await render();
}

start();
