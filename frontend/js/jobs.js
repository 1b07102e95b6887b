// Jobs page: submit generate / train / tune / validate, watch progress by polling GET /jobs
// (1 s while anything runs, 5 s otherwise), cancel, and read every error message in full.
// The form is built from the API's schema of each kind's params (GET /job-kinds): its
// fields, labels (titles), defaults and bounds are the server's, never repeated here.

import { roleAtLeast } from "./api.js";
import { describeValue, el, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });
const FAST_POLL_MS = 1000;
const SLOW_POLL_MS = 5000;

const HELP = {
  generate: "Simulate closed-loop responses with varied tunings and synthesise responses with chosen features, for calibrators to grade.",
  train: "Train the cost model (MLP ensemble) on every stored grade.",
  tune: "Tune P, Q, R per region against a cost model (latest when none is chosen); optionally score every candidate on a set of plants.",
  validate: "Compare a controller set with the default weights (and the previous set) on each chosen plant: step responses, failure flags, predicted grades and EUDC tracking, with a deploy verdict from the higher-fidelity plant.",
};

const KINDS = ["generate", "train", "tune", "validate"];

const state = { kind: "tune", jobs: [], timer: null, canSubmit: false, costModels: [], controllers: [], plants: null, schemas: {} };

/**
 * One form field per property of a kind's params schema, in the schema's order.
 * A field's control: its ``x-widget`` (cost_model, controller, plants, plant_set; "none" =
 * not in the form), else from its JSON type (enum → choice, or optional when nullable;
 * boolean, integer, array → list, string → text).
 */
function fieldsOf(schema) {
  return Object.entries(schema?.properties ?? {}).flatMap(([name, prop]) => {
    if (prop["x-widget"] === "none") return [];
    const variants = prop.anyOf ?? [prop];
    const nullable = variants.some((v) => v.type === "null");
    const main = variants.find((v) => v.type !== "null") ?? {};
    let type = prop["x-widget"];
    if (!type) {
      if (main.enum) type = nullable ? "optional" : "choice";
      else type = { boolean: "bool", integer: "int", array: "list" }[main.type] ?? "text";
    }
    return [{ name, type, label: prop.title ?? name, choices: main.enum ?? [], placeholder: prop["x-placeholder"] ?? "default",
      value: prop["x-default"] ?? prop.default, min: main.minimum, max: main.maximum,
      required: (schema.required ?? []).includes(name) }];
  });
}

/** The plant checklist of a validate job: one checkbox per named plant, defaults checked. */
function plantChecklist({ name, value }) {
  const wanted = value ?? [];
  const plants = state.plants?.plants ?? wanted.map((p) => ({ name: p, description: "" }));
  return el("fieldset", { class: "plant-checklist", id: `f-${name}` }, el("legend", { text: "plants" }),
    plants.map((p) => {
      const box = el("input", { type: "checkbox", name, value: p.name, checked: wanted.includes(p.name), id: `f-${name}-${p.name}` });
      box.dataset.type = "plants";
      return el("label", { class: "check", title: p.description, for: box.id }, box, ` ${p.name}`,
        p.name === state.plants?.higher_fidelity ? el("span", { class: "hint", text: " (verdict)" }) : null);
    }));
}

function input(field) {
  const { name, label, type, choices, placeholder, value } = field;
  const id = `f-${name}`;
  let control;
  if (type === "plants") return el("div", { class: "field wide" }, plantChecklist(field));
  if (type === "plant_set") {
    control = el("select", { id, name }, el("option", { value: "", text: "design model only" }),
      (state.plants?.plant_sets ?? []).map((s) => el("option", { value: s.name, text: `${s.name}: ${s.description}` })));
  } else if (type === "optional") {
    control = el("select", { id, name }, el("option", { value: "", text: placeholder }), choices.map((c) => el("option", { value: c, text: c })));
  } else if (type === "bool") control = el("input", { type: "checkbox", id, name, checked: value !== false });
  else if (type === "choice") control = el("select", { id, name }, choices.map((c) => el("option", { value: c, selected: c === value, text: c })));
  else if (type === "cost_model") {
    control = el("select", { id, name }, el("option", { value: "", text: "latest" }),
      state.costModels.map((m) => el("option", { value: m.id, text: `#${m.id} ${m.name} v${m.version}` })));
  } else if (type === "controller") {
    control = el("select", { id, name, required: true }, state.controllers.length ? null : el("option", { value: "", text: "none yet" }),
      state.controllers.map((c) => el("option", { value: c.id, text: `#${c.id} (${c.created_at ?? ""})` })));
  } else {
    const int = type === "int";
    control = el("input", { type: int ? "number" : "text", id, name, value: value ?? "", step: int ? 1 : null,
      min: int ? field.min ?? null : null, max: int ? field.max ?? null : null, required: field.required || null });
  }
  control.dataset.type = type;
  return el("div", { class: "field" }, el("label", { for: id, text: label }), control);
}

function renderForm() {
  for (const button of $("kind-tabs").children) button.setAttribute("aria-pressed", String(button.dataset.kind === state.kind));
  $("kind-help").textContent = HELP[state.kind];
  const submit = el("button", { type: "submit", class: "primary", id: "job-submit", text: `Submit ${state.kind} job` });
  $("job-form").replaceChildren(...fieldsOf(state.schemas[state.kind]).map(input), submit);
}

/** Read the form into params; blank optional fields are left out (server defaults apply). */
function readParams() {
  const params = {};
  for (const control of $("job-form").querySelectorAll("input, select")) {
    const raw = control.type === "checkbox" ? control.checked : control.value.trim();
    const type = control.dataset.type;
    // Every box of the checklist is read, so none checked sends [] (the server says why not).
    if (type === "plants") params[control.name] = [...(params[control.name] ?? []), ...(raw ? [control.value] : [])];
    else if (type === "bool") params[control.name] = raw;
    else if (raw === "") continue;
    else if (type === "int" || type === "cost_model" || type === "controller") params[control.name] = Number(raw);
    else if (type === "list") params[control.name] = raw.split(/[\s,]+/).filter(Boolean).map(Number);
    else params[control.name] = raw;
  }
  return params;
}

async function submitJob(api, event) {
  event.preventDefault();
  const params = readParams();
  $("submit-status").textContent = "Submitting…";
  try {
    const job = await api.submitJob(state.kind, params);
    $("submit-status").textContent = `Job #${job.id} (${job.kind}) ${job.status}.`;
    await refresh(api);
  } catch (err) {
    $("submit-status").textContent = "Not submitted — see the error above.";
    showError(err, `Submit ${state.kind} job`);
  }
}

function resultLinks(result) {
  if (!result) return "—";
  const parts = [];
  if (result.cost_model_id != null) parts.push(el("a", { href: `models.html?id=${result.cost_model_id}`, text: `cost model #${result.cost_model_id}` }));
  if (result.controller_set_id != null) parts.push(el("a", { href: `controllers.html?id=${result.controller_set_id}`, text: `controller set #${result.controller_set_id}` }));
  for (const [key, value] of Object.entries(result)) {
    if (key === "cost_model_id" || key === "controller_set_id") continue;
    parts.push(el("span", { text: `${key}: ${describeValue(value)}` }));
  }
  return el("div", {}, parts.map((p) => el("div", {}, p)));
}

function jobRow(api, job) {
  const pct = Math.round((job.progress ?? 0) * 100);
  const active = job.status === "queued" || job.status === "running";
  const cancel = state.canSubmit && active
    ? el("button", { type: "button", class: "danger", "data-cancel": job.id, text: "Cancel", onclick: () => cancelJob(api, job) })
    : null;
  const row = el("tr", { "data-job-id": job.id, "data-status": job.status, "data-progress": job.progress ?? 0 },
    el("td", { class: "num", text: job.id }),
    el("td", { text: job.kind }),
    el("td", {}, el("span", { class: `state state-${job.status}`, text: job.status })),
    el("td", { class: "progress-cell" },
      el("progress", { max: 100, value: pct, "aria-label": `job ${job.id} progress` }),
      el("div", { class: "hint" }, `${pct} %${job.message ? " · " + job.message : ""}`)),
    el("td", { class: "params" }, el("code", { text: describeValue(job.params) })),
    el("td", {}, resultLinks(job.result)),
    el("td", { text: (job.created_at ?? "").replace("T", " ").slice(0, 19) }),
    el("td", {}, cancel));
  const rows = [row];
  if (job.error) {
    rows.push(el("tr", { class: "error-row" }, el("td", { colspan: 8 },
      el("strong", { text: `Job #${job.id} failed:` }), el("pre", { class: "job-error", text: job.error }))));
  }
  return rows;
}

async function cancelJob(api, job) {
  try {
    await api.cancelJob(job.id);
    await refresh(api);
  } catch (err) {
    showError(err, `Cancel job #${job.id}`);
  }
}

// Engineers see whether any worker is online to run what they queue.
function renderWorkers(workers) {
  const alive = workers.filter((w) => w.alive);
  const line = $("workers-status");
  line.hidden = false;
  line.classList.toggle("warn", alive.length === 0);
  // A worker that has just started compiles its kernels first (about a minute cold): it is
  // online but takes no job yet, so it is named as warming up (state from GET /workers).
  const warming = alive.filter((w) => w.state === "warming up");
  const names = alive.map((w) => (w.state === "warming up" ? `${w.executor_id}: warming up` : w.executor_id));
  line.textContent = alive.length
    ? `Workers online: ${alive.length} (${names.join(", ")})` +
      (warming.length === alive.length ? " · warming up (compiling kernels): queued jobs start when one is ready" : "")
    : "⚠ No job worker is online: queued jobs wait until one starts (mpctune worker).";
  line.classList.toggle("warn", alive.length === 0 || warming.length === alive.length);
  line.dataset.alive = String(alive.length);
  line.dataset.warming = String(warming.length);
}

async function refreshWorkers(api) {
  try {
    renderWorkers(await api.listWorkers());
  } catch (err) {
    showError(err, "Loading workers");
  }
}

async function refresh(api) {
  clearTimeout(state.timer);
  if (state.canSubmit) refreshWorkers(api);
  let delay = SLOW_POLL_MS;
  try {
    state.jobs = await api.listJobs({ status: $("filter-status").value || null, kind: $("filter-kind").value || null });
    $("jobs-body").replaceChildren(...state.jobs.flatMap((job) => jobRow(api, job)));
    if (state.jobs.length === 0) $("jobs-body").append(el("tr", {}, el("td", { colspan: 8, class: "muted", text: "No jobs." })));
    const active = state.jobs.some((j) => j.status === "queued" || j.status === "running");
    delay = active ? FAST_POLL_MS : SLOW_POLL_MS;
    $("poll-status").textContent = `Updated ${new Date().toLocaleTimeString()} · every ${delay / 1000} s`;
  } catch (err) {
    showError(err, "Loading jobs");
    $("poll-status").textContent = "Update failed; retrying.";
  }
  state.timer = setTimeout(() => refresh(api), delay);
}

async function loadSchemas(api) {
  try {
    state.schemas = await api.request("GET", "/job-kinds");
  } catch (err) {
    showError(err, "Loading the job parameters");
  }
}

async function loadChoices(api) {
  const [models, controllers, plants] = await Promise.allSettled([api.listCostModels(), api.listControllers(), api.listPlants()]);
  if (models.status === "fulfilled") state.costModels = models.value;
  else showError(models.reason, "Loading cost models");
  if (plants.status === "fulfilled") state.plants = plants.value;
  else showError(plants.reason, "Loading plants");
  if (controllers.status === "fulfilled") state.controllers = controllers.value;
  else showError(controllers.reason, "Loading controllers");
}

async function main({ api, me }) {
  state.canSubmit = roleAtLeast(me.role, "engineer");
  $("submit-card").hidden = !state.canSubmit;
  for (const kind of KINDS) {
    $("kind-tabs").append(el("button", { type: "button", "data-kind": kind, text: kind,
      onclick: () => { state.kind = kind; renderForm(); } }));
  }
  $("job-form").addEventListener("submit", (event) => submitJob(api, event));
  $("filter-status").addEventListener("change", () => refresh(api));
  $("filter-kind").addEventListener("change", () => refresh(api));
  await Promise.all([loadSchemas(api), state.canSubmit ? loadChoices(api) : null]);
  renderForm();
  await refresh(api);
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Jobs page"));
