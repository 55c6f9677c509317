// Clinical words for the screens: blocks and repetitions (the API says iteration and episode),
// what a metric means and which way is better, errors in cm, and what became of the
// therapist's corrections, in plain sentences. Screens count from 1.

export const METRICS = {
  M1: { label: "Robot assistance", unit: "N", better: "lower is better", digits: 1 },
  M2: { label: "Smoothness", unit: "SPARC", better: "higher is smoother", digits: 2 },
  keypoint_error: { label: "Corner accuracy error", unit: "cm", better: "lower is better", digits: 1, scale: 100 },
  rms_error: { label: "Path error", unit: "cm", better: "lower is better", digits: 1, scale: 100 },
};

/** "Robot assistance (N, lower is better)". */
export function metricTitle(key) {
  const m = METRICS[key];
  return `${m.label} (${m.unit}, ${m.better})`;
}

/** A metric value in its screen unit ("2.3" cm for 0.023 m); "–" when missing. */
export function metricValue(key, value) {
  const m = METRICS[key];
  if (value === null || value === undefined || !Number.isFinite(value)) return "–";
  return (value * (m.scale || 1)).toFixed(m.digits);
}

export function cm(metres, digits = 1) {
  return Number.isFinite(metres) ? `${(metres * 100).toFixed(digits)} cm` : "–";
}

/** "Block 2 of 5 · Repetition 3 of 5" from 0-based iteration/episode indices. */
export function blockText(iteration, episode, iterations, episodes) {
  const b = Math.min(iteration + 1, iterations);
  const r = Math.min(episode + 1, episodes);
  return `Block ${b} of ${iterations} · Repetition ${r} of ${episodes}`;
}

export const METHOD_LABELS = {
  proposed: "Therapist-guided (proposed)",
  baseline1: "Variable stiffness (baseline 1)",
  baseline2: "Direct force transmission (baseline 2)",
  reproduced: "Skill model, no therapist (reproduced)",
};

const LIMIT_WORDS = {
  max_speed: ["the speed limit", (v) => `the speed limit of ${v.toFixed(2)} m/s`],
  max_acceleration: ["the acceleration limit", (v) => `the acceleration limit of ${v.toFixed(1)} m/s²`],
  max_deformation: ["the limit on leaving the set shape", (v) => `the ${(v * 100).toFixed(0)} cm limit on leaving the set shape`],
};

/** Plain words for a safety bound the update ran into: "the speed limit of 0.60 m/s". */
export function limitWords(bound, limit) {
  if (bound && bound.startsWith("workspace")) return "the robot's safe workspace";
  const words = LIMIT_WORDS[bound];
  if (!words) return "a safety limit";
  return Number.isFinite(limit) ? words[1](limit) : words[0];
}

/** Whether a correction shaped the next path: "used", "used at 62 %" or "not used: …". */
export function correctionOutcome(c, governor) {
  if (c.dropped === "edge") return { used: false, text: "not used: too close to the start or end of the repetition" };
  if (c.dropped === "older") return { used: false, text: "not used: only the last 5 repetitions of a block shape the next one" };
  if (c.dropped === "rejected") return { used: false, text: "not used: the new path failed its safety check (the previous path was kept)" };
  if (!(c.share > 0)) {
    return { used: false, text: `not used: it would have broken ${limitWords(governor && governor.limited_by, governor && governor.limit)}` };
  }
  if (c.share < 0.995) return { used: true, text: `used at ${Math.round(c.share * 100)} %` };
  return { used: true, text: "used" };
}

/** One sentence on what the last update did with the therapist's input (or null). */
export function updateSummary(metrics) {
  if (!metrics) return null;
  const corrections = metrics.corrections || [];
  const governor = metrics.governor;
  if (metrics.rejected) {
    return { kind: "rejected", text: `The new path was not used: it would have broken ${limitWords(metrics.rejected_bound, NaN)}. The patient continues on the previous path; your corrections below were not applied.` };
  }
  if (!corrections.length) return { kind: "none", text: "No corrections in this block: no push went over 10 N." };
  const used = corrections.filter((c) => correctionOutcome(c, governor).used).length;
  if (governor && governor.limited_by && governor.scale < 0.995) {
    return { kind: "scaled", text: `Your corrections were scaled to ${Math.round(governor.scale * 100)} % so that the guided path stays within ${limitWords(governor.limited_by, governor.limit)} (${used} of ${corrections.length} used).` };
  }
  return { kind: "used", text: `${used} of ${corrections.length} correction(s) shaped the next block's path.` };
}

/**
 * A server error without developer prefixes: "invalid request: body.code: String should
 * match pattern '…'" becomes "Code: use letters, digits, '.' and '-'…". `fields` maps a field
 * name to [what the form calls it, what to write instead when the pattern does not match].
 */
export function cleanError(detail, errors, fields = {}) {
  const items = Array.isArray(errors) ? errors : [];
  if (!items.length) {
    const text = String(detail || "").replace(/^invalid request:\s*/, "").replace(/\b(body|query|path)\.[\w.]+:\s*/g, "");
    return capital(text.replace(/^Value error,\s*/, ""));
  }
  return items.slice(0, 3).map((e) => {
    const loc = (e.loc || []).filter((p) => !["body", "query", "path"].includes(p));
    const [name, hint] = fields[loc.at(-1)] || [humanField(loc), null];
    let msg = String(e.msg || "invalid").replace(/^Value error,\s*/, "");
    if (/should match pattern/.test(msg)) msg = hint || "contains characters that are not allowed";
    return name ? `${name}: ${msg}` : capital(msg);
  }).join("; ");
}

function humanField(loc) {
  const text = loc.filter((p) => typeof p === "string").join(" ").replace(/_/g, " ").trim();
  return capital(text);
}

function capital(text) {
  return text ? text.charAt(0).toUpperCase() + text.slice(1) : text;
}

/** Link states in words (the panel's web/words.py says the same). */
export const LINK_WORDS = { good: "good", degraded: "slow", lost: "LOST", unknown: "measuring" };

/** "therapist (dashboard): good, 42 ms, 0 % lost" for one entry of a frame's `links`. */
export function linkLine(l) {
  const who = `${l.role} (${l.channel})`;
  const word = LINK_WORDS[l.state] || l.state;
  if (l.rtt_ms === null || l.rtt_ms === undefined) return `${who}: ${word}`;
  return `${who}: ${word}, ${Math.round(l.rtt_ms)} ms, ${Math.round(100 * l.loss)} % lost`;
}
