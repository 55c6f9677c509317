// The card a patient whose account is not linked to a record sees on their page: enter the
// one-time invitation code from the therapist (POST /api/invitations/accept).

import { api, h } from "./api.js";

export function invitationCard(onLinked) {
  const code = h("input", { id: "invitation-code", required: true, autocomplete: "off", placeholder: "ABCD-EFGH-JKMN", maxlength: 14, class: "mono" });
  const error = h("p", { class: "error-text", role: "alert", id: "invitation-error" });
  const form = h("form", { class: "card", "aria-labelledby": "invitation-title", id: "invitation-form" },
    h("h2", { id: "invitation-title" }, "Connect your account to your therapy"),
    h("p", {}, "Your account is not connected to a patient record yet. Enter the invitation code your therapist gave you."),
    h("label", { for: "invitation-code" }, "Invitation code"), code, error,
    h("div", { class: "row" }, h("button", { type: "submit", class: "primary" }, "Connect")));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    try {
      await api("/api/invitations/accept", { method: "POST", json: { code: code.value.trim().toUpperCase() } });
      onLinked();
    } catch (err) {
      error.textContent = err.message;
    }
  });
  return form;
}
