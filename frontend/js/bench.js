// Bench page: open a refinement session on a controller set, and watch one — its runs by
// status, the calibrators' answers, per-region incumbents and every run the bench was asked
// for — refreshed every 2 s while it runs (10 s otherwise).  Talks to /refinements.

import { roleAtLeast } from "./api.js";
import { el, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "engineer" });
const FAST_POLL_MS = 2000;
const SLOW_POLL_MS = 10000;

/** Form fields: [param, label, default, type]; blank fields take the server's default. */
const FIELDS = [
  ["runs_per_region", "bench runs per region (the offline controller's included)", 6, "int"],
  ["regions", "regions (e.g. 0,3,7; empty = all of the set's)", "", "list"],
  ["bench", "bench name", "bench", "text"],
  ["trust_factor", "trust region: largest factor on a weight", 3, "float"],
  ["run_timeout_s", "longest wait for a run [s]", 3600, "int"],
];

const state = { selected: null, timer: null, canOpen: false };
const fmt = (x, digits = 2) => (x === null || x === undefined ? "—" : Number(x).toFixed(digits));
const running = (s) => s && (s.job.status === "queued" || s.job.status === "running");

function renderForm(api) {
  const sets = el("select", { id: "r-controller_set_id", name: "controller_set_id" });
  const evidence = el("select", { id: "r-evidence", name: "evidence" },
    el("option", { value: "compare", text: "compare with the incumbent's run (Compare page)" }),
    el("option", { value: "grade", text: "grade every run (Grade page)" }),
    el("option", { value: "both", text: "both" }));
  const fields = [
    el("div", { class: "field" }, el("label", { for: sets.id, text: "controller set to refine" }), sets),
    ...FIELDS.map(([name, label, value, type]) => {
      const input = el("input", { id: `r-${name}`, name, type: type === "text" || type === "list" ? "text" : "number", value, step: type === "float" ? "any" : null });
      input.dataset.type = type;
      return el("div", { class: "field" }, el("label", { for: input.id, text: label }), input);
    }),
    el("div", { class: "field" }, el("label", { for: evidence.id, text: "what the calibrators give" }), evidence),
  ];
  const submit = el("button", { type: "submit", class: "primary", id: "refine-open", text: "Open session", disabled: !state.canOpen });
  $("refine-form").replaceChildren(...fields, submit);
  $("refine-form").onsubmit = (event) => openSession(api, event);
}

async function loadSets(api) {
  try {
    const sets = await api.request("GET", "/controllers");
    $("r-controller_set_id").replaceChildren(...sets.map((s) =>
      el("option", { value: s.id, text: `#${s.id} · ${s.n_regions} regions${s.fit_to_deploy === false ? " · not fit to deploy" : ""}` })));
    if (!sets.length) $("open-status").textContent = "No controller set yet: tune one first (Jobs page).";
  } catch (err) {
    showError(err, "Controller sets");
  }
}

function readParams() {
  const params = { controller_set_id: Number($("r-controller_set_id").value), evidence: $("r-evidence").value };
  for (const input of $("refine-form").querySelectorAll("input")) {
    const raw = input.value.trim();
    if (raw === "") continue;
    const type = input.dataset.type;
    params[input.name] = type === "list" ? raw.split(/[\s,]+/).filter(Boolean).map(Number) : type === "text" ? raw : Number(raw);
  }
  return params;
}

async function openSession(api, event) {
  event.preventDefault();
  $("open-status").textContent = "Opening…";
  try {
    const session = await api.request("POST", "/refinements", { body: { params: readParams() } });
    state.selected = session.job.id;
    $("open-status").textContent = `Session #${session.job.id} ${session.job.status}: start the bench on it.`;
    await refresh(api);
  } catch (err) {
    $("open-status").textContent = "Not opened — see the error above.";
    showError(err, "Open session");
  }
}

function renderList(api, sessions) {
  $("session-list").replaceChildren(...sessions.map((s) => el("li", {},
    el("button", {
      type: "button", class: s.job.id === state.selected ? "link current" : "link", "data-session": s.job.id,
      "aria-current": s.job.id === state.selected ? "true" : null,
      onclick: () => { state.selected = s.job.id; refresh(api); },
      text: `#${s.job.id} · ${s.job.status} · set #${s.controller_set_id} · ${s.bench}`,
    }))));
  if (!sessions.length) $("session-list").replaceChildren(el("li", { class: "hint", text: "No session yet." }));
}

function summary(api, s) {
  const job = s.job;
  const by = s.runs_by_status;
  const lines = [
    el("p", {}, el("strong", { text: `Iteration ${s.iteration}` }), ` · ${s.phase} · `,
      el("span", { class: `state state-${job.status}`, text: job.status })),
    el("p", { id: "runs-by-status" }, `Runs: ${by.requested} on the bench, ${by.uploaded} waiting for the calibrators, ${by.answered} answered, ${by.withdrawn} withdrawn · answers: ${s.bench_comparisons} comparisons, ${s.bench_grades} grades`),
    el("progress", { max: 100, value: Math.round((job.progress ?? 0) * 100), "aria-label": `session ${job.id} progress` }),
    el("p", { class: "hint", text: job.message ?? "" }),
  ];
  if (by.uploaded > 0) {
    lines.push(el("p", {}, "Calibrators: the bench runs come first on the ",
      el("a", { href: "compare.html", text: "Compare page" }), " and the ", el("a", { href: "grade.html", text: "Grade page" }), "."));
  }
  if (s.stop_reason) lines.push(el("p", { text: `Finished: ${s.stop_reason}.` }));
  if (s.result_controller_set_id != null) {
    lines.push(el("p", {}, "Refined set: ", el("a", { href: `controllers.html?id=${s.result_controller_set_id}`, text: `controller set #${s.result_controller_set_id}` })));
  }
  if (job.error) lines.push(el("pre", { class: "job-error", text: job.error }));
  if (state.canOpen && running(s)) {
    lines.push(el("button", { type: "button", class: "danger", id: "session-cancel", text: "Cancel session", onclick: () => cancel(api, s) }));
  }
  $("session-title").textContent = `Session #${job.id} on set #${s.controller_set_id}`;
  $("session-summary").replaceChildren(...lines);
}

function renderRegions(s) {
  $("regions-body").replaceChildren(...s.regions.map((r) => el("tr", { "data-region": r.region },
    el("td", { class: "num", text: r.region }),
    el("td", { text: r.reason ? `${r.status}: ${r.reason}` : r.status }),
    el("td", { class: "num", text: `${r.runs} of ${r.budget}` }),
    el("td", { class: "num", text: r.incumbent_run ?? "—" }),
    el("td", { class: "num", text: fmt(r.incumbent_bench_grade) }),
    el("td", { class: "num", text: fmt(r.offline_bench_grade) }))));
  if (!s.regions.length) $("regions-body").replaceChildren(el("tr", {}, el("td", { colspan: 6, class: "hint", text: "No run proposed yet." })));
}

// The knobs a run moved, by name, as factors on the offline weights ("offline" for none).
function knobText(knobs, names) {
  const moved = (knobs ?? []).map((k, i) => [names[i] ?? `knob ${i + 1}`, Math.exp(k)])
    .filter(([, f]) => Math.abs(f - 1) >= 0.005);
  return moved.length ? moved.map(([n, f]) => `${n} ×${f.toFixed(2)}`).join(", ") : "offline";
}

function renderRuns(runs, names) {
  $("runs-body").replaceChildren(...runs.map((r) => el("tr", { "data-run": r.id },
    el("td", { class: "num", text: r.id }),
    el("td", { class: "num", text: r.region }),
    el("td", { class: "num", text: r.attempt }),
    el("td", { text: r.purpose ?? "" }),
    el("td", { text: r.status }),
    el("td", { class: "knobs", text: knobText(r.knobs, names) }),
    el("td", { class: "num", text: fmt(r.twin_grade) }),
    el("td", { class: "num", text: fmt(r.predicted_bench_grade) }))));
}

async function cancel(api, s) {
  try {
    await api.request("POST", `/refinements/${s.job.id}/cancel`);
    await refresh(api);
  } catch (err) {
    showError(err, `Cancel session #${s.job.id}`);
  }
}

async function refresh(api) {
  clearTimeout(state.timer);
  let delay = SLOW_POLL_MS;
  try {
    const sessions = await api.request("GET", "/refinements");
    if (state.selected === null && sessions.length) state.selected = sessions[0].job.id;
    renderList(api, sessions);
    const current = sessions.find((s) => s.job.id === state.selected)
      ?? (state.selected !== null ? await api.request("GET", `/refinements/${state.selected}`) : null);
    if (current) {
      summary(api, current);
      renderRegions(current);
      renderRuns(await api.request("GET", `/refinements/${current.job.id}/runs`), current.knob_names ?? []);
      if (running(current)) delay = FAST_POLL_MS;
    }
    $("poll-status").textContent = `Updated ${new Date().toLocaleTimeString()} · every ${delay / 1000} s`;
  } catch (err) {
    $("poll-status").textContent = "Update failed; retrying.";
    showError(err, "Bench sessions");
  }
  state.timer = setTimeout(() => refresh(api), delay);
}

if (started) {
  const { api, me } = started;
  state.canOpen = roleAtLeast(me.role, "engineer");
  const wanted = Number(new URLSearchParams(window.location.search).get("id"));
  if (wanted) state.selected = wanted;
  renderForm(api);
  Promise.all([loadSets(api), refresh(api)]).then(() => { document.body.dataset.ready = "true"; });
}
