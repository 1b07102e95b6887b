// Compare page: two responses side by side on shared axes; ← left better, → right better,
// = tie, posted to POST /comparisons with an idempotency key. The next pair is fetched and
// drawn into a hidden buffer while the calibrator looks at this one.

import { PlotBuffers } from "./buffers.js";
import { drawAll, outputSeries, paddedRange, responseFigure } from "./plots.js";
import { newClientKey, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });
const state = { pair: null, next: null, key: null, physical: false, count: 0, busy: false };

const pairId = (pair) => `${pair.a.trajectory_id},${pair.b.trajectory_id}`;

/** One y range per output covering both responses, so the sides are comparable. */
function sharedRange(pair, output, physical) {
  const values = [];
  for (const item of [pair.a, pair.b]) {
    const s = outputSeries(item.series, output, physical);
    values.push(...s.y, s.y0, s.r, s.lo, s.hi);
  }
  return paddedRange(values);
}

/** How a pair is drawn into a buffer: titles and four plots on shared axes. */
const PAIR_DRAWING = {
  id: pairId,
  key: (pair, view) => `${pairId(pair)}|${view.physical}`,
  async render(root, pair, view) {
    root.querySelector("[data-title='a']").textContent = `A (left) · trajectory #${pair.a.trajectory_id} · region ${pair.a.region}`;
    root.querySelector("[data-title='b']").textContent = `B (right) · trajectory #${pair.b.trajectory_id} · region ${pair.b.region}`;
    const plots = [];
    for (const output of [1, 2]) {
      const yRange = sharedRange(pair, output, view.physical);
      for (const [side, item] of [["a", pair.a], ["b", pair.b]]) {
        plots.push([root.querySelector(`[data-plot='${side}${output}']`),
          responseFigure(item, output, { physical: view.physical, yRange })]);
      }
    }
    await drawAll(plots);
  },
};
const buffers = new PlotBuffers([...document.querySelectorAll("#pair [data-buffer]")], PAIR_DRAWING);

/** Put state.pair on screen: a swap when it is drawn ahead, else a draw of the front. */
async function show() {
  const pair = state.pair;
  for (const id of ["left-better", "right-better", "tie"]) $(id).disabled = !pair;
  $("empty").hidden = Boolean(pair);
  buffers.setVisible(Boolean(pair));
  if (!pair) return;
  const swapped = await buffers.show(pair, state);
  document.body.dataset.pair = pairId(pair);
  document.body.dataset.shownBy = swapped ? "swap" : "draw";
  document.body.dataset.renderedAt = String(performance.now());
}

let generation = 0; // bumped by every prepareNext; an older one gives up
let drawingBehind = Promise.resolve(); // draws into the back buffer, one at a time

/** Fetch the pair after the one on screen (neither of its trajectories) and draw it behind. */
async function prepareNext(api) {
  const mine = ++generation;
  delete document.body.dataset.drawnAhead;
  state.next = null;
  if (!state.pair) return;
  const next = await api.pair({ exclude: [state.pair.a.trajectory_id, state.pair.b.trajectory_id] });
  await drawingBehind;
  if (mine !== generation || !next) return;
  const drawing = buffers.prepare(next, state);
  drawingBehind = drawing.catch(() => {}); // a failed draw must not block the next one
  await drawing;
  if (mine === generation) state.next = next;
  else delete document.body.dataset.drawnAhead;
}

async function advance(api, pair) {
  state.pair = pair;
  state.key = newClientKey();
  await show();
  prepareNext(api).catch((err) => showError(err, "Drawing the next pair ahead"));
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
    // The pair drawn ahead is still uncompared; without one, ask now that this one is stored.
    await advance(api, state.next ?? (await api.pair()));
  } catch (err) {
    showError(err, `Comparison #${a.trajectory_id} vs #${b.trajectory_id}`);
  } finally {
    state.busy = false;
  }
}

async function redraw(api) {
  buffers.invalidateBack();
  await show();
  await prepareNext(api);
}

function onKey(api, event) {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  if (event.key === "ArrowLeft") choose(api, "a");
  else if (event.key === "ArrowRight") choose(api, "b");
  else if (event.key === "=") choose(api, "tie");
  else if (event.key === "p" || event.key === "P") {
    $("physical").checked = !$("physical").checked;
    state.physical = $("physical").checked;
    redraw(api).catch((err) => showError(err, "Drawing"));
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
    redraw(api).catch((err) => showError(err, "Drawing"));
  });
  await advance(api, await api.pair());
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Compare page"));
