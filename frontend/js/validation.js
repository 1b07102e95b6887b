// Controllers page, validation part: the deploy verdict banner, default-vs-tuned step
// responses on every validated plant side by side, per-plant features / flags / predicted
// grades, EUDC tracking tuned vs default, and the list of validations (docs/api.md,
// "Validations").  Pure rendering over the API client; controllers.js calls it.

import { PLOT_CONFIG } from "./plots.js";
import { el, fmt } from "./shell.js";

const $ = (id) => document.getElementById(id);
const WEIGHT_STYLE = Object.freeze({
  default: { dash: "dash", color: "#7a7f85", width: 2, name: "default weights" },
  tuned: { dash: "solid", color: null, width: 2.5, name: "tuned" },
  previous: { dash: "dot", color: "#6b3fa0", width: 2, name: "previous set" },
});
const OUTPUT_COLOR = { y1: "#0b5cad", y2: "#a3410f" };

/** The verdict banner: red "not fit to deploy" with reasons, green fit, grey no verdict. */
export function renderVerdict(controller) {
  const card = $("verdict-card");
  const verdict = controller.verdict;
  card.hidden = false;
  const banner = $("verdict");
  const latest = controller.latest_validation;
  let state = "none";
  let text = "Not validated yet: submit a validate job (default: design model and the higher-fidelity plant).";
  if (verdict && verdict.fit_to_deploy === false) {
    state = "unfit";
    text = `Not fit to deploy (validation #${latest.id} on ${verdict.plant})`;
  } else if (verdict && verdict.fit_to_deploy === true) {
    state = "fit";
    text = `Fit to deploy${verdict.complete ? "" : " over what was checked"} (validation #${latest.id} on ${verdict.plant})`;
  } else if (latest) {
    text = `No verdict for validation #${latest.id}: ${latest.legacy ? "an old single-plant validation without baseline" : "the higher-fidelity plant was not validated"}.`;
  }
  banner.className = `verdict-banner verdict-${state}`;
  banner.dataset.verdict = state;
  banner.textContent = text;
  const reasons = verdict?.fit_to_deploy === false ? verdict.reasons : [];
  $("verdict-reasons").replaceChildren(...reasons.map((r) => el("li", { text: r })));
  const notes = [...(latest?.notes ?? [])];
  if (verdict && !verdict.complete) notes.push("Partial check: only some regions, or no EUDC, were validated.");
  if (verdict?.rule) {
    notes.push(`Rule on ${verdict.plant}: grade below default by > ${verdict.rule.grade_margin}, EGR RMS ratio > ${verdict.rule.max_egr_rms_ratio}, or flags ${verdict.rule.unfit_flag_kinds.join("/")}.`);
  }
  $("verdict-notes").replaceChildren(...notes.map((n) => el("span", { class: "note", text: n })));
}

function layout(title, yTitle) {
  return {
    title: { text: title, font: { size: 13 }, x: 0.01, xanchor: "left" },
    margin: { l: 52, r: 10, t: 32, b: 40 },
    xaxis: { title: { text: "time [s]" } }, yaxis: { title: { text: yTitle } },
    legend: { orientation: "h", x: 1, xanchor: "right", y: 1.2, font: { size: 10 } },
  };
}

function responseTraces(r, key) {
  const tEnd = r.t[r.t.length - 1];
  const traces = [{ type: "scatter", mode: "lines", x: [r.t[0], tEnd], y: [1, 1], name: "reference", line: { dash: "dot", color: "#1b1f24", width: 1 } }];
  for (const name of ["default", "previous", "tuned"]) {
    if (!r[name]) continue;
    const s = WEIGHT_STYLE[name];
    traces.push({ type: "scatter", mode: "lines", x: r.t, y: r[name][key], name: s.name, line: { dash: s.dash, color: s.color ?? OUTPUT_COLOR[key], width: s.width } });
  }
  return traces;
}

/** One column per validated plant: boost and EGR step responses of `region`, side by side. */
export async function renderPlantResponses(api, controller, region) {
  const latest = controller.latest_validation;
  const card = $("plants-card");
  if (!latest || latest.legacy || !latest.regions.length) { card.hidden = true; return; }
  card.hidden = false;
  const shown = latest.regions.includes(region) ? region : latest.regions[0];
  $("plants-title").textContent = `Region ${shown}: default vs tuned weights on each plant`;
  $("plants-note").textContent = shown === region ? "" : `Region ${region} was not validated; showing region ${shown}.`;
  const columns = latest.plants.map((plant) => el("div", { class: "plant-column", "data-plant": plant },
    el("h3", { text: plant }),
    el("div", { id: `cmp-${plant}-y1`, class: "chart small", role: "img", "aria-label": `Boost step response on ${plant}` }),
    el("div", { id: `cmp-${plant}-y2`, class: "chart small", role: "img", "aria-label": `EGR step response on ${plant}` })));
  const grid = $("plant-charts");
  grid.style.setProperty("--plants", String(latest.plants.length));
  grid.replaceChildren(...columns);
  await Promise.all(latest.plants.map(async (plant) => {
    const r = await api.controllerPlantResponses(controller.id, plant, shown);
    await Promise.all(["y1", "y2"].map((key) => window.Plotly.react($(`cmp-${plant}-${key}`), responseTraces(r, key),
      layout(`${key === "y1" ? "Boost" : "EGR rate"} on ${plant}`, `${key} [normalised]`), PLOT_CONFIG)));
  }));
  renderFeatures(latest, shown);
}

function flagText(entry) {
  if (!entry) return "—";
  if (entry.error) return `error: ${entry.error}`;
  return entry.flags?.length ? entry.flags.join(", ") : "none";
}

/** Per plant: every validated region's predicted grades and failure flags, weight set by set. */
export function renderComparison(controller) {
  const latest = controller.latest_validation;
  const card = $("comparison-card");
  if (!latest || latest.legacy) { card.hidden = true; return; }
  card.hidden = false;
  const sets = latest.weight_sets.filter((w) => w !== "previous" || latest.previous_controller_set_id !== null);
  const tables = latest.plants.map((plant) => {
    const regions = latest.per_plant[plant]?.regions ?? {};
    const head = el("tr", {}, el("th", { class: "num", text: "Region" }),
      sets.map((w) => el("th", { class: "num", text: `Grade ${w}` })), el("th", { class: "num", text: "Δ tuned − default" }),
      sets.map((w) => el("th", { text: `Flags ${w}` })));
    const rows = Object.keys(regions).map(Number).sort((a, b) => a - b).map((r) => {
      const e = regions[String(r)];
      const delta = e.tuned?.grade != null && e.default?.grade != null ? e.tuned.grade - e.default.grade : null;
      return el("tr", { "data-plant": plant, "data-region": r },
        el("td", { class: "num", text: r }),
        sets.map((w) => el("td", { class: "num", text: fmt(e[w]?.grade, 3) })),
        el("td", { class: delta !== null && delta < 0 ? "num worse" : "num", text: delta === null ? "—" : `${delta >= 0 ? "+" : "−"}${fmt(Math.abs(delta), 3)}` }),
        sets.map((w) => el("td", { class: e[w]?.flags?.length || e[w]?.error ? "flags flagged" : "flags", text: flagText(e[w]) })));
    });
    return el("div", { class: "plant-table", "data-plant": plant }, el("h3", { text: plant }),
      el("div", { class: "table-scroll" }, el("table", { class: "data comparison" }, el("thead", {}, head), el("tbody", {}, rows))));
  });
  $("comparison-tables").replaceChildren(...tables);
  const prev = latest.previous_controller_set_id;
  $("comparison-note").textContent = `Predicted grades (0–10, higher is better) from the set's cost model${latest.cost_model_id != null ? ` #${latest.cost_model_id}` : ""}. `
    + (prev !== null ? `"previous" is controller set #${prev}.` : "No earlier controller set to compare with.");
}

/** Feature values of one region: one column per plant × (tuned, default). */
function renderFeatures(latest, region) {
  const names = latest.features?.names ?? [];
  const cols = latest.plants.flatMap((plant) => ["tuned", "default"].map((w) => ({ plant, w })));
  const head = el("tr", {}, el("th", { text: "Feature" }), cols.map((c) => el("th", { class: "num", text: `${c.plant} ${c.w}` })));
  const rows = names.map((name, i) => el("tr", {}, el("td", { text: `${name}${latest.features.units?.[i] ? ` [${latest.features.units[i]}]` : ""}` }),
    cols.map((c) => el("td", { class: "num", text: fmt(latest.per_plant[c.plant]?.regions?.[String(region)]?.[c.w]?.features?.[i], 3) }))));
  $("features-title").textContent = `Features of region ${region} (${latest.features?.set ?? ""})`;
  $("features-table").replaceChildren(el("thead", {}, head), el("tbody", {}, rows));
}

/** EUDC RMS / max tracking errors of tuned and default weights on every plant. */
export function renderEudc(controller) {
  const latest = controller.latest_validation;
  const card = $("eudc-card");
  const plants = (latest?.plants ?? []).filter((p) => latest.per_plant[p]?.eudc?.tuned || latest.per_plant[p]?.eudc?.default);
  if (!latest || latest.legacy || !plants.length) { card.hidden = true; return; }
  card.hidden = false;
  const rows = plants.map((plant) => {
    const e = latest.per_plant[plant].eudc;
    const ratio = e.egr_rms_ratio;
    return el("tr", { "data-plant": plant },
      el("td", { text: plant }),
      el("td", { class: "num", text: fmt(e.tuned?.boost_rms_kpa, 3) }), el("td", { class: "num", text: fmt(e.default?.boost_rms_kpa, 3) }),
      el("td", { class: "num", text: fmt(e.boost_rms_ratio, 3) }),
      el("td", { class: "num", text: fmt(e.tuned?.egr_rms, 3) }), el("td", { class: "num", text: fmt(e.default?.egr_rms, 3) }),
      el("td", { class: ratio != null && ratio > 1 ? "num worse" : "num", text: fmt(ratio, 3) }),
      el("td", { class: "num", text: fmt(e.tuned?.egr_max, 3) }), el("td", { class: "num", text: fmt(e.default?.egr_max, 3) }));
  });
  $("eudc-body").replaceChildren(...rows);
}

/** Every validation of the set, newest first, with its verdict. */
export function renderValidations(controller) {
  const list = controller.validations ?? [];
  $("validations-card").hidden = false;
  const rows = list.map((v) => el("tr", { "data-validation-id": v.id },
    el("td", { class: "num", text: v.id }),
    el("td", { text: (v.created_at ?? "").replace("T", " ").slice(0, 19) }),
    el("td", { text: v.plants.join(", ") }),
    el("td", { class: v.fit_to_deploy === false ? "worse" : "", text: v.legacy ? "legacy (no baseline)" : v.fit_to_deploy === null ? "no verdict" : v.fit_to_deploy ? "fit" : `not fit (${v.reasons.length} reason${v.reasons.length === 1 ? "" : "s"})` }),
    el("td", {}, v.job_id != null ? el("a", { href: `jobs.html`, text: `job #${v.job_id}` }) : "—")));
  if (!rows.length) rows.push(el("tr", {}, el("td", { colspan: 5, class: "muted", text: "No validations yet." })));
  $("validations-body").replaceChildren(...rows);
}
