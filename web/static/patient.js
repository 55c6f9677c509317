// The patient page: the live patient view of a running session, own sessions, progress.

import { api, fmt, h, mount, progressText, progressValue, statusBadge } from "./api.js";
import { lineChart } from "./charts.js";
import { invitationCard } from "./invitation.js";
import { requireLogin, setupLinkIndicator, showAccount } from "./shell.js";

const main = document.getElementById("main");
let shownLive = null; // id of the session whose view is on screen

function liveCard(s) {
  return h("section", { class: "card", "aria-labelledby": "live-title", id: "live-card" },
    h("div", { class: "row" }, h("h2", { id: "live-title" }, "Your exercise"), statusBadge(s.status)),
    h("p", { class: "big", id: "progress-text" }, progressText(s)),
    h("progress", { max: 1, value: progressValue(s), "aria-label": "session progress" }),
    h("p", { class: "hint" }, "Follow the blue ball with your hand. If anything feels wrong, press Stop now in the view or simply let go: the robot holds still."),
    h("iframe", { class: "viewer patient", id: "patient-view", src: `/viz/${s.id}/patient/`, title: "Your 3D exercise view" }));
}

function progressChart(sessionId, metrics) {
  const rows = metrics.iterations;
  return lineChart({
    title: `Session #${sessionId}: how much help the robot gave`, xLabel: "iteration", yLabel: "N", integerX: true,
    series: [{ label: "corrective force (less is better)", color: "#1e5ae6", points: rows.map((r) => ({ x: r.index + 1, y: r.M1_mean, sd: r.M1_sd })) }],
  });
}

async function historyCard(items) {
  if (!items.length) {
    return h("section", { class: "card" }, h("h2", {}, "Your sessions"), h("div", { class: "empty" }, "No sessions yet. Your therapist creates them; they appear here."));
  }
  const latestDone = items.find((s) => s.status === "completed") || items[0];
  const metrics = await api(`/api/sessions/${latestDone.id}/metrics`);
  return h("section", { class: "card", "aria-labelledby": "history-title" }, h("h2", { id: "history-title" }, "Your sessions"),
    h("div", { class: "grid2" },
      h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Session"), h("th", {}, "Status"), h("th", {}, "Progress"))),
        h("tbody", {}, items.map((s) => h("tr", { "data-session": s.id }, h("td", {}, `#${s.id} · ${new Date(s.created_at).toLocaleDateString()}`),
          h("td", {}, statusBadge(s.status)), h("td", {}, progressText(s)))))),
      progressChart(latestDone.id, metrics)),
    h("p", { class: "muted" }, `Latest result: corrective force ${fmt(metrics.iterations.at(-1)?.M1_mean, 1)} N in the last iteration.`));
}

async function refresh() {
  const page = await api("/api/sessions?limit=50");
  const live = page.items.find((s) => ["running", "paused"].includes(s.status));
  const slot = document.getElementById("live-slot");
  if (live && shownLive !== live.id) {
    shownLive = live.id;
    mount(slot, liveCard(live));
  } else if (live) {
    document.getElementById("progress-text").textContent = progressText(live);
  } else if (!live && shownLive !== "none") {
    shownLive = "none";
    mount(slot, h("section", { class: "card" }, h("h2", {}, "Your exercise"),
      h("div", { class: "empty" }, "No session is running right now. When your therapist starts one, it appears here by itself.")));
  }
  mount(document.getElementById("history-slot"), await historyCard(page.items));
}

async function start() {
  setupLinkIndicator();
  const account = await requireLogin(main, { title: "Log in to your therapy" });
  if (account.role !== "patient") {
    location.replace("/app/");
    return;
  }
  showAccount(account, () => location.reload());
  if (!account.patient_ids.length) {  // not linked yet: accept the therapist's invitation
    mount(main, invitationCard(() => location.reload()));
    return;
  }
  mount(main, h("div", { id: "live-slot" }), h("div", { id: "history-slot" }));
  await refresh();
  setInterval(() => refresh().catch(() => {}), 3000);
}

start();
