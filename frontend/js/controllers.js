// Controllers page: per-region P, Q, R with eigenvalues, predicted grades before / after
// tuning, step responses default vs tuned, EUDC tracking, and JSON / .mat downloads.

import { PLOT_CONFIG } from "./plots.js";
import { download, el, fillKv, fmt, showError, startPage } from "./shell.js";
import { renderComparison, renderEudc, renderPlantResponses, renderValidations, renderVerdict } from "./validation.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "engineer" });
const state = { controller: null, region: null };

// Rows and columns of the weights: P and Q weigh the MPC's states, R its inputs
// (docs/interfaces.md: x = (p_im, p_em, W_c, F_egr), u = (u_thr, u_egr, u_vgt)).
const STATES = [
  ["p_im", "intake manifold pressure"], ["p_em", "exhaust manifold pressure"],
  ["W_c", "compressor mass flow"], ["F_egr", "EGR fraction"],
];
const INPUTS = [["u_thr", "throttle"], ["u_egr", "EGR valve"], ["u_vgt", "VGT position"]];
const MATRICES = [
  ["P", "terminal state weight", STATES], ["Q", "state weight", STATES], ["R", "input weight", INPUTS],
];

function axisName([symbol, meaning], scope) {
  return el("th", { scope, title: meaning, text: symbol });
}

function matrixTable(name, what, axes, matrix, eigenvalues) {
  const named = (matrix ?? []).length === axes.length;
  const head = named ? el("thead", {}, el("tr", {}, el("td", {}), axes.map((a) => axisName(a, "col")))) : null;
  const body = (matrix ?? []).map((row, i) => el("tr", {},
    named ? axisName(axes[i], "row") : null, row.map((v) => el("td", { text: fmt(v, 4) }))));
  const eig = (eigenvalues ?? []).map((v) => fmt(v, 4)).join(", ");
  const size = `${matrix?.length ?? 0}×${matrix?.[0]?.length ?? 0}`;
  return el("div", { "data-matrix": name },
    el("table", { class: "matrix" }, el("caption", { text: `${name}: ${what} (${size})` }), head, el("tbody", {}, body)),
    el("div", { class: "hint", text: `eigenvalues: ${eig || "—"}` }));
}

function showWeights(region) {
  $("weights-card").hidden = false;
  $("weights-title").textContent = `Weights of region ${region.region} (θ = ${region.theta?.map((v) => fmt(v, 4)).join(", ")})`;
  $("matrices").replaceChildren(...MATRICES.map(([name, what, axes]) =>
    matrixTable(name, what, axes, region[name], region.eigenvalues?.[name])));
}

function responseLayout(title, yTitle) {
  return {
    title: { text: title, font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 56, r: 12, t: 34, b: 44 },
    xaxis: { title: { text: "time [s]" } }, yaxis: { title: { text: yTitle } },
    legend: { orientation: "h", x: 1, xanchor: "right", y: 1.16 },
  };
}

async function showResponses(api, id, region) {
  $("responses-card").hidden = false;
  $("responses-title").textContent = `Step responses of region ${region} before / after tuning`;
  let r;
  try {
    r = await api.controllerResponses(id, region);
  } catch (err) {
    // A set stored without the tune job's responses still shows its validations.
    if (err.status !== 404) throw err;
    $("responses-card").hidden = true;
    return;
  }
  const draw = (div, key, title) => {
    const tEnd = r.t[r.t.length - 1];
    const data = [
      { type: "scatter", mode: "lines", x: [r.t[0], tEnd], y: [1, 1], name: "reference", line: { dash: "dot", color: "#1b1f24", width: 1 } },
      { type: "scatter", mode: "lines", x: r.t, y: r.default[key], name: "default", line: { dash: "dash", color: "#7a7f85", width: 2 } },
      { type: "scatter", mode: "lines", x: r.t, y: r.tuned[key], name: "tuned", line: { color: key === "y1" ? "#0b5cad" : "#a3410f", width: 2.5 } },
    ];
    return window.Plotly.react($(div), data, responseLayout(title, `${key} [normalised]`), PLOT_CONFIG);
  };
  await Promise.all([draw("resp-y1", "y1", "Boost (y1)"), draw("resp-y2", "y2", "EGR rate (y2)")]);
}

/** Boost shown in kPa (given in Pa when values are large), EGR rate in %. */
function cycleUnits(values, kind) {
  const big = values.some((v) => Math.abs(v) > 1000);
  if (kind === "boost") return big ? { scale: 1e-3, unit: "kPa" } : { scale: 1, unit: "kPa" };
  return values.every((v) => Math.abs(v) <= 1.5) ? { scale: 100, unit: "%" } : { scale: 1, unit: "%" };
}

async function showCycle(api, id) {
  $("cycle-card").hidden = false;
  let cycle;
  try {
    cycle = await api.controllerCycle(id);
  } catch (err) {
    if (err.status !== 404) throw err;
    $("cycle-note").textContent = `Not validated yet (${err.detail}). Submit a validate job for controller set #${id}.`;
    for (const div of ["cycle-boost", "cycle-egr"]) $(div).hidden = true;
    fillKv($("tracking"), {});
    return;
  }
  for (const div of ["cycle-boost", "cycle-egr"]) $(div).hidden = false;
  $("cycle-note").textContent = `Solid = achieved (tuned), dashed = reference${cycle.default ? ", dotted grey = default weights" : ""}${cycle.plant ? `; plant ${cycle.plant}` : ""}.`;
  const draw = (div, kind, title) => {
    const u = cycleUnits(cycle[kind], kind);
    const data = [
      { type: "scatter", mode: "lines", x: cycle.t, y: cycle[`${kind}_ref`].map((v) => v * u.scale), name: "reference", line: { dash: "dash", color: "#1b1f24", width: 1.5 } },
      { type: "scatter", mode: "lines", x: cycle.t, y: cycle[kind].map((v) => v * u.scale), name: "achieved", line: { color: kind === "boost" ? "#0b5cad" : "#a3410f", width: 1.8 } },
    ];
    if (cycle.default) data.push({ type: "scatter", mode: "lines", x: cycle.t, y: cycle.default[kind].map((v) => v * u.scale), name: "default weights", line: { dash: "dot", color: "#7a7f85", width: 1.4 } });
    return window.Plotly.react($(div), data, responseLayout(title, `${kind} [${u.unit}]`), PLOT_CONFIG);
  };
  await Promise.all([draw("cycle-boost", "boost", "Boost pressure"), draw("cycle-egr", "egr", "EGR rate")]);
  fillKv($("tracking"), cycle.tracking);
}

async function selectRegion(api, index) {
  const c = state.controller;
  const region = c.regions.find((r) => r.region === index) ?? c.regions[0];
  state.region = region.region;
  for (const row of $("regions-body").children) row.classList.toggle("selected", row.dataset.region === String(region.region));
  showWeights(region);
  await Promise.all([showResponses(api, c.id, region.region), renderPlantResponses(api, c, region.region)]);
}

/** Change of cost in words as well as sign: lower cost is better. */
function describeChange(change) {
  if (change === null) return "—";
  const verdict = change < 0 ? "better" : change > 0 ? "worse" : "same";
  return `${change >= 0 ? "+" : "−"}${fmt(Math.abs(change), 3)} (${verdict})`;
}

function regionRow(api, r) {
  const change = r.score_tuned != null && r.score_default != null ? r.score_tuned - r.score_default : null;
  const row = el("tr", { "data-region": r.region, tabindex: 0 },
    el("td", { class: "num", text: r.region }), el("td", { class: "num", text: fmt(r.theta?.[0], 4) }),
    el("td", { class: "num", text: fmt(r.theta?.[1], 3) }), el("td", { class: "num", text: fmt(r.score_default, 3) }),
    el("td", { class: "num", text: fmt(r.score_tuned, 3) }),
    el("td", { class: "num", text: describeChange(change) }));
  const pick = () => selectRegion(api, r.region).catch((err) => showError(err, `Region ${r.region}`));
  row.addEventListener("click", pick);
  row.addEventListener("keydown", (event) => { if (event.key === "Enter") pick(); });
  return row;
}

/** One line on a tune job's polish on the engine stand-in (provenance.polish). */
function polishSummary(p) {
  if (!p) return "none";
  const polished = [...new Set(p.rounds.flatMap((r) => r.kept))].sort((a, b) => a - b);
  const kept = polished.length ? `region${polished.length > 1 ? "s" : ""} ${polished.join(", ")}` : "no region";
  const back = p.fell_back ?? []; // absent in sets polished before the fallback existed
  const moved = back.length ? `; fell back to calmer or default weights in region${back.length > 1 ? "s" : ""} ${back.join(", ")}` : "";
  const cycles = p.rounds.reduce((n, r) => n + r.cycle.length, 0) + (p.fallback?.length ?? 0);
  const rounds = `${p.rounds.length} round${p.rounds.length > 1 ? "s" : ""}`;
  return `on ${p.plant}, ${rounds}: kept in ${kept} of ${p.rounds[0]?.regions.length ?? 0} polished${moved} (${cycles} drive cycles)`;
}

async function showController(api, id) {
  for (const row of $("controllers-body").children) row.classList.toggle("selected", row.dataset.id === String(id));
  const c = await api.getController(id);
  state.controller = c;
  $("detail-empty").hidden = true;
  $("detail-card").hidden = false;
  $("regions-card").hidden = false;
  $("detail-title").textContent = `Controller set #${c.id}`;
  const { polish, ...provenance } = c.provenance ?? {};
  fillKv($("provenance"), { created: c.created_at, ...provenance, polish: polishSummary(polish), validations: c.validations?.length ?? 0 });
  renderVerdict(c);
  renderComparison(c);
  renderEudc(c);
  renderValidations(c);
  $("regions-body").replaceChildren(...c.regions.map((r) => regionRow(api, r)));
  document.body.dataset.controllerId = String(c.id);
  await Promise.all([selectRegion(api, state.region ?? c.regions[0]?.region), showCycle(api, c.id)]);
}

async function downloadMat(api) {
  const id = state.controller.id;
  try {
    download(await api.controllerMat(id), `controller-set-${id}.mat`);
  } catch (err) {
    showError(err, `Download controller set #${id} (.mat)`);
  }
}

function downloadJson() {
  const c = state.controller;
  download(new Blob([JSON.stringify(c, null, 2)], { type: "application/json" }), `controller-set-${c.id}.json`);
}

async function main({ api }) {
  $("download-mat").addEventListener("click", () => downloadMat(api));
  $("download-json").addEventListener("click", downloadJson);
  const list = (await api.listControllers()).sort((a, b) => b.id - a.id); // newest first
  $("controllers-body").replaceChildren(...list.map((c) => {
    const p = c.provenance ?? {};
    const row = el("tr", { "data-id": c.id, tabindex: 0 },
      el("td", { class: "num", text: c.id }),
      el("td", { text: (p.cost_model_id ?? c.cost_model_id) != null ? `#${p.cost_model_id ?? c.cost_model_id}` : "—" }),
      el("td", { text: p.plant ?? "—" }), el("td", { text: p.preset ?? "—" }),
      el("td", { text: c.validated === undefined ? "—" : c.validated ? "yes" : "no" }),
      el("td", { class: c.fit_to_deploy === false ? "worse" : "", text: c.fit_to_deploy == null ? "—" : c.fit_to_deploy ? "fit" : "not fit" }),
      el("td", { text: (c.created_at ?? "").replace("T", " ").slice(0, 19) }));
    row.addEventListener("click", () => {
      history.replaceState(null, "", `?id=${c.id}`);
      showController(api, c.id).catch((err) => showError(err, `Controller set #${c.id}`));
    });
    return row;
  }));
  if (!list.length) $("controllers-body").append(el("tr", {}, el("td", { colspan: 7, class: "muted", text: "No controller sets yet: submit a tune job." })));
  const wanted = new URLSearchParams(window.location.search).get("id") ?? (list.length ? list[0].id : null);
  if (wanted !== null) await showController(api, wanted);
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Controllers page"));
