// Models page: cost models, their metrics per split, predicted vs given grades, and the label
// counts, self-consistency and agreement of the calibrators behind them.

import { PLOT_CONFIG } from "./plots.js";
import { download, el, fillKv, fmt, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "engineer" });
const SPLIT_STYLE = {
  train: { symbol: "circle", color: "#0b5cad" },
  dev: { symbol: "square", color: "#a3410f" },
  test: { symbol: "diamond", color: "#2d6a2d" },
};

/** Metrics as a split × metric table when nested ({train: {rmse, ...}}), else a list. */
function metricsTable(metrics) {
  const splits = Object.entries(metrics ?? {}).filter(([, v]) => v && typeof v === "object");
  if (!splits.length) {
    const list = el("dl", { class: "kv" });
    fillKv(list, metrics);
    return list;
  }
  const names = [...new Set(splits.flatMap(([, v]) => Object.keys(v)))];
  return el("table", { class: "data", id: "metrics-table" },
    el("thead", {}, el("tr", {}, el("th", { text: "split" }), names.map((n) => el("th", { class: "num", text: n })))),
    el("tbody", {}, splits.map(([split, v]) => el("tr", { "data-split": split }, el("td", { text: split }),
      names.map((n) => el("td", { class: "num", text: fmt(v[n], 3) }))))));
}

function drawScatter(predictions) {
  const { given = [], predicted = [], split = [] } = predictions ?? {};
  const splits = [...new Set(split)];
  const data = (splits.length ? splits : ["all"]).map((name) => {
    const idx = given.map((_, i) => i).filter((i) => !splits.length || split[i] === name);
    const style = SPLIT_STYLE[name] ?? { symbol: "x", color: "#555" };
    return {
      type: "scatter", mode: "markers", name: `${name} (${idx.length})`,
      x: idx.map((i) => given[i]), y: idx.map((i) => predicted[i]),
      marker: { symbol: style.symbol, color: style.color, size: 7, opacity: 0.75, line: { width: 0.5, color: "#fff" } },
      hovertemplate: `${name}: given %{x:.1f}, predicted %{y:.2f}<extra></extra>`,
    };
  });
  data.push({ type: "scatter", mode: "lines", x: [0, 10], y: [0, 10], name: "perfect", line: { dash: "dash", color: "#1b1f24", width: 1 }, hoverinfo: "skip" });
  const layout = {
    margin: { l: 56, r: 16, t: 16, b: 48 },
    xaxis: { title: { text: "given grade" }, range: [-0.5, 10.5], constrain: "domain" },
    yaxis: { title: { text: "predicted grade" }, range: [-0.5, 10.5], scaleanchor: "x", constrain: "domain" },
    legend: { orientation: "h", y: 1.08 },
  };
  return window.Plotly.react($("scatter"), data, layout, PLOT_CONFIG);
}

function renderRaters(raters, agreement) {
  $("raters-body").replaceChildren(...(raters ?? []).map((r) => el("tr", { "data-user-id": r.user_id },
    el("td", { text: r.name }), el("td", { class: "num", text: r.user_id }),
    el("td", { class: "num", text: r.n_labels }), el("td", { class: "num", text: fmt(r.self_consistency, 3) }))));
  if (!(raters ?? []).length) $("raters-body").append(el("tr", {}, el("td", { colspan: 4, class: "muted", text: "No human labels." })));
  fillKv($("agreement"), agreement);
}

async function showModel(api, id) {
  for (const row of $("models-body").children) row.classList.toggle("selected", row.dataset.id === String(id));
  const model = await api.getCostModel(id);
  $("detail-empty").hidden = true;
  for (const card of ["detail-card", "scatter-card", "raters-card"]) $(card).hidden = false;
  const fs = model.feature_set;
  $("detail-title").textContent = `Cost model #${model.id} · ${model.name} v${model.version}`;
  fillKv($("provenance"), {
    feature_set: typeof fs === "object" && fs ? `${fs.name} v${fs.version}` : fs,
    labels: model.n_labels, created: model.created_at, ...(model.provenance ?? {}),
  });
  $("metrics").replaceChildren(metricsTable(model.metrics));
  renderRaters(model.raters, model.agreement);
  await drawScatter(model.predictions);
  document.body.dataset.modelId = String(model.id);
}

async function downloadLabels(api, format) {
  try {
    const body = await api.listLabels({ format });
    const text = format === "csv" ? body : JSON.stringify(body, null, 2);
    download(new Blob([text], { type: format === "csv" ? "text/csv" : "application/json" }), `labels.${format}`);
  } catch (err) {
    showError(err, `Download labels (${format})`);
  }
}

async function main({ api }) {
  $("labels-csv").addEventListener("click", () => downloadLabels(api, "csv"));
  $("labels-json").addEventListener("click", () => downloadLabels(api, "json"));
  // Newest first (the API's order too): the latest model is the one an engineer looks for.
  const models = (await api.listCostModels()).sort((a, b) => b.id - a.id);
  $("models-body").replaceChildren(...models.map((m) => {
    const fs = m.feature_set;
    const row = el("tr", { "data-id": m.id, tabindex: 0 },
      el("td", { class: "num", text: m.id }), el("td", {}, el("a", { href: `?id=${m.id}`, text: m.name })),
      el("td", { class: "num", text: m.version }),
      el("td", { text: typeof fs === "object" && fs ? `${fs.name} v${fs.version}` : fs }),
      el("td", { class: "num", text: m.n_labels }), el("td", { text: (m.created_at ?? "").replace("T", " ").slice(0, 19) }));
    row.addEventListener("click", (event) => {
      event.preventDefault();
      history.replaceState(null, "", `?id=${m.id}`);
      showModel(api, m.id).catch((err) => showError(err, `Cost model #${m.id}`));
    });
    return row;
  }));
  if (!models.length) $("models-body").append(el("tr", {}, el("td", { colspan: 6, class: "muted", text: "No cost models yet: submit a train job." })));
  const wanted = new URLSearchParams(window.location.search).get("id") ?? (models.length ? models[0].id : null);
  if (wanted !== null) await showModel(api, wanted);
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Models page"));
