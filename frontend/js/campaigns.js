// Campaigns page: start a feedback campaign, and watch one — its round, the grades still
// wanted and per-region status with how sure each region's result is — refreshed every
// 2 s while it runs (10 s otherwise).  Talks to /campaigns through the shared ApiClient.

import { roleAtLeast } from "./api.js";
import { el, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });
const FAST_POLL_MS = 2000;
const SLOW_POLL_MS = 10000;

/** Start-form fields: [param, label, default, type]; blank fields take the server's default. */
const FIELDS = [
  ["rounds", "feedback rounds", 3, "int"],
  ["budget", "answers (grades + comparisons) in all", 60, "int"],
  ["regions", "regions (e.g. 0,3,7; empty = all 12)", "", "list"],
  ["n_initial", "initial points per region", 10, "int"],
  ["iterations", "iterations per region", 15, "int"],
  ["round_timeout_s", "longest wait for a round's answers [s]", 3600, "int"],
  ["seed", "seed", 0, "int"],
];

const state = { selected: null, timer: null, canStart: false };

function renderForm(api) {
  const fields = FIELDS.map(([name, label, value, type]) => {
    const input = el("input", { id: `c-${name}`, name, type: type === "int" ? "number" : "text", value, min: type === "int" ? 0 : null });
    input.dataset.type = type;
    return el("div", { class: "field" }, el("label", { for: input.id, text: label }), input);
  });
  // Plant set of every round's tuning: options from GET /plants (filled in by loadPlantSets).
  const plantSet = el("select", { id: "c-plant_set", name: "plant_set" },
    el("option", { value: "", text: "design model only" }));
  fields.push(el("div", { class: "field" }, el("label", { for: plantSet.id, text: "tune on plant set" }), plantSet));
  const submit = el("button", { type: "submit", class: "primary", id: "campaign-start", text: "Start campaign", disabled: !state.canStart });
  $("campaign-form").replaceChildren(...fields, submit);
  $("campaign-form").onsubmit = (event) => startCampaign(api, event);
  if (!state.canStart) $("start-status").textContent = "Engineers start campaigns; you can watch them here.";
}

async function loadPlantSets(api) {
  try {
    const { plant_sets: sets } = await api.request("GET", "/plants");
    $("c-plant_set").append(...sets.filter((s) => s.name !== "design").map((s) =>
      el("option", { value: s.name, text: `${s.name}: ${s.description}` })));
  } catch (err) {
    showError(err, "Plant sets");
  }
}

function readParams() {
  const params = {};
  for (const input of $("campaign-form").querySelectorAll("input")) {
    const raw = input.value.trim();
    if (raw === "") continue;
    params[input.name] = input.dataset.type === "list" ? raw.split(/[\s,]+/).filter(Boolean).map(Number) : Number(raw);
  }
  if ($("c-plant_set").value) params.plant_set = $("c-plant_set").value;
  return params;
}

async function startCampaign(api, event) {
  event.preventDefault();
  $("start-status").textContent = "Starting…";
  try {
    const campaign = await api.request("POST", "/campaigns", { body: { params: readParams() } });
    state.selected = campaign.job.id;
    $("start-status").textContent = `Campaign #${campaign.job.id} ${campaign.job.status}.`;
    await refresh(api);
  } catch (err) {
    $("start-status").textContent = "Not started — see the error above.";
    showError(err, "Start campaign");
  }
}

const fmt = (x, digits = 2) => (x === null || x === undefined ? "—" : Number(x).toFixed(digits));
const running = (c) => c && (c.job.status === "queued" || c.job.status === "running");

function renderList(api, campaigns) {
  $("campaign-list").replaceChildren(...campaigns.map((c) => el("li", {},
    el("button", {
      type: "button", class: c.job.id === state.selected ? "link current" : "link", "data-campaign": c.job.id,
      "aria-current": c.job.id === state.selected ? "true" : null,
      onclick: () => { state.selected = c.job.id; refresh(api); },
      text: `#${c.job.id} · ${c.job.status} · round ${c.round}/${c.rounds}`,
    }))));
  if (!campaigns.length) $("campaign-list").replaceChildren(el("li", { class: "hint", text: "No campaign yet." }));
}

function summary(api, c) {
  const job = c.job;
  const pct = Math.round((job.progress ?? 0) * 100);
  const lines = [
    el("p", {}, el("strong", { text: `Round ${c.round} of ${c.rounds}` }), ` · ${c.phase} · `,
      el("span", { class: `state state-${job.status}`, text: job.status })),
    el("p", { id: "grades-wanted" }, el("strong", { text: `Grades still wanted: ${c.grades_wanted}` }),
      ` · received this round: ${c.grades_received} · answers so far: ${c.answers} of ${c.budget}`),
    el("progress", { max: 100, value: pct, "aria-label": `campaign ${job.id} progress` }),
    el("p", { class: "hint", text: job.message ?? "" }),
  ];
  if (c.grades_wanted > 0) {
    lines.push(el("p", { id: "wanted-where" }, "Calibrators: ",
      el("a", { href: "grade.html", text: `${c.wanted_on_grade_page} on the Grade page` }), ", ",
      el("a", { href: "compare.html", text: `${c.wanted_on_compare_page} on the Compare page` }),
      " — the new responses come first there."));
  }
  if (c.stop_reason) lines.push(el("p", { text: `Stopped: ${c.stop_reason}.` }));
  if (c.controller_set_id != null) {
    lines.push(el("p", {}, "Delivered: ", el("a", { href: `controllers.html?id=${c.controller_set_id}`, text: `controller set #${c.controller_set_id}` })));
  }
  if (job.error) lines.push(el("pre", { class: "job-error", text: job.error }));
  if (state.canStart && running(c)) {
    lines.push(el("button", { type: "button", class: "danger", id: "campaign-cancel", text: "Cancel campaign", onclick: () => cancel(api, c) }));
  }
  $("campaign-title").textContent = `Campaign #${job.id}`;
  $("campaign-summary").replaceChildren(...lines);
}

function renderRegions(c) {
  $("regions-body").replaceChildren(...c.regions.map((r) => el("tr", { "data-region": r.region },
    el("td", { class: "num", text: r.region }),
    el("td", { text: r.status }),
    el("td", { class: "num", text: r.items }),
    el("td", { class: "num", text: r.answered }),
    el("td", { text: r.source }),
    el("td", { class: "num", text: fmt(r.mean) }),
    el("td", { class: "num", text: `± ${fmt(r.std)}` }),
    el("td", { class: "num", text: `${Math.round(100 * r.confidence)} %` }))));
  if (!c.regions.length) $("regions-body").replaceChildren(el("tr", {}, el("td", { colspan: 8, class: "hint", text: "No round has proposed anything yet (training and tuning come first)." })));
}

function jobLink(id) {
  return id == null ? "—" : el("a", { href: "jobs.html", text: `#${id}` });
}

function renderRounds(c) {
  $("rounds-body").replaceChildren(...c.history.map((r) => el("tr", { "data-round": r.round },
    el("td", { class: "num", text: r.final ? `${r.round} (final)` : r.round }),
    el("td", { text: r.phase }),
    el("td", {}, jobLink(r.train_job_id)),
    el("td", {}, jobLink(r.tune_job_id)),
    el("td", { class: "num", text: r.items }),
    el("td", { class: "num", text: r.answered }),
    el("td", { class: "num", text: fmt(r.delivered_mean) }))));
}

async function cancel(api, c) {
  try {
    await api.request("POST", `/campaigns/${c.job.id}/cancel`);
    await refresh(api);
  } catch (err) {
    showError(err, `Cancel campaign #${c.job.id}`);
  }
}

async function refresh(api) {
  clearTimeout(state.timer);
  let delay = SLOW_POLL_MS;
  try {
    const campaigns = await api.request("GET", "/campaigns");
    if (state.selected === null && campaigns.length) state.selected = campaigns[0].job.id;
    renderList(api, campaigns);
    const current = campaigns.find((c) => c.job.id === state.selected)
      ?? (state.selected !== null ? await api.request("GET", `/campaigns/${state.selected}`) : null);
    if (current) {
      summary(api, current);
      renderRegions(current);
      renderRounds(current);
      if (running(current)) delay = FAST_POLL_MS;
    }
    $("poll-status").textContent = `Updated ${new Date().toLocaleTimeString()} · every ${delay / 1000} s`;
  } catch (err) {
    $("poll-status").textContent = "Update failed; retrying.";
    showError(err, "Campaigns");
  }
  state.timer = setTimeout(() => refresh(api), delay);
}

if (started) {
  const { api, me } = started;
  state.canStart = roleAtLeast(me.role, "engineer");
  const wanted = Number(new URLSearchParams(window.location.search).get("id"));
  if (wanted) state.selected = wanted;
  renderForm(api);
  Promise.all([loadPlantSets(api), refresh(api)]).then(() => { document.body.dataset.ready = "true"; });
}
