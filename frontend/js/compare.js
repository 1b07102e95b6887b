// Compare page: two responses side by side on shared axes; ← left better, → right better,
// = tie, posted to POST /comparisons with an idempotency key.

import { drawAll, outputSeries, paddedRange, responseFigure } from "./plots.js";
import { newClientKey, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });
const state = { pair: null, key: null, physical: false, count: 0, busy: false };

/** One y range per output covering both responses, so the sides are comparable. */
function sharedRange(pair, output) {
  const values = [];
  for (const item of [pair.a, pair.b]) {
    const s = outputSeries(item.series, output, state.physical);
    values.push(...s.y, s.y0, s.r, s.lo, s.hi);
  }
  return paddedRange(values);
}

async function render() {
  const pair = state.pair;
  $("pair").hidden = !pair;
  $("empty").hidden = Boolean(pair);
  for (const id of ["left-better", "right-better", "tie"]) $(id).disabled = !pair;
  if (!pair) return;
  $("title-a").textContent = `A (left) · trajectory #${pair.a.trajectory_id} · region ${pair.a.region}`;
  $("title-b").textContent = `B (right) · trajectory #${pair.b.trajectory_id} · region ${pair.b.region}`;
  const pairs = [];
  for (const output of [1, 2]) {
    const yRange = sharedRange(pair, output);
    for (const [side, item] of [["a", pair.a], ["b", pair.b]]) {
      pairs.push([$(`plot-${side}${output}`), responseFigure(item, output, { physical: state.physical, yRange })]);
    }
  }
  await drawAll(pairs);
  document.body.dataset.pair = `${pair.a.trajectory_id},${pair.b.trajectory_id}`;
  document.body.dataset.renderedAt = String(performance.now());
}

async function load(api) {
  // The next pair is asked for only after the last outcome is stored: GET /labelling/pair
  // returns the first pair this user has not compared yet, so asking earlier repeats it.
  state.pair = await api.pair();
  state.key = newClientKey();
  await render();
}

async function choose(api, outcome) {
  if (!state.pair || state.busy) return;
  state.busy = true;
  const { a, b } = state.pair;
  try {
    await api.submitComparison({ aId: a.trajectory_id, bId: b.trajectory_id, outcome, clientKey: state.key });
    state.count += 1;
    $("compare-count").textContent = `Compared this session: ${state.count}`;
    const said = { a: "A better", b: "B better", tie: "tie" }[outcome];
    $("status").textContent = `Saved #${a.trajectory_id} vs #${b.trajectory_id}: ${said}.`;
    await load(api);
  } catch (err) {
    showError(err, `Comparison #${a.trajectory_id} vs #${b.trajectory_id}`);
  } finally {
    state.busy = false;
  }
}

function onKey(api, event) {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  if (event.key === "ArrowLeft") choose(api, "a");
  else if (event.key === "ArrowRight") choose(api, "b");
  else if (event.key === "=") choose(api, "tie");
  else if (event.key === "p" || event.key === "P") {
    $("physical").checked = !$("physical").checked;
    state.physical = $("physical").checked;
    render().catch((err) => showError(err, "Drawing"));
  } else return;
  event.preventDefault();
}

async function main({ api }) {
  document.addEventListener("keydown", (event) => onKey(api, event));
  $("left-better").addEventListener("click", () => choose(api, "a"));
  $("right-better").addEventListener("click", () => choose(api, "b"));
  $("tie").addEventListener("click", () => choose(api, "tie"));
  $("physical").addEventListener("change", () => {
    state.physical = $("physical").checked;
    render().catch((err) => showError(err, "Drawing"));
  });
  await load(api);
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Compare page"));
