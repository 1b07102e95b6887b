// Compare page: two responses on shared axes, side by side or overlaid (O); ← A better,
// → B better, = tie, with optional per-output verdicts (1–3 boost, 4–6 EGR) stored with the
// comparison.  Choosing swaps to the pair drawn ahead at once; the POST runs in the
// background (a failed one is kept and retried before the next, a 401 is reported once).
// Pairs already compared in this tab are not served again, recent trajectories are excluded,
// and sides are shuffled so the same trajectory does not sit on side A.

import { PlotBuffers } from "./buffers.js";
import { comparePairs } from "./compare-pairs.js";
import { drawAll, outputSeries, overlayFigure, paddedRange, responseFigure, settlingBand } from "./plots.js";
import { newClientKey, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });
const state = { pair: null, next: null, key: null, physical: false, overlay: false, count: 0, verdicts: {} };

const pairId = (pair) => `${pair.a.trajectory_id},${pair.b.trajectory_id}`;

/** One y range per output covering both responses, so the sides are comparable. */
function sharedRange(pair, output, physical) {
  const values = [];
  for (const item of [pair.a, pair.b]) {
    const s = outputSeries(item.series, output, physical, settlingBand(item, output));
    values.push(...s.y, ...(s.measured ?? []), s.y0, s.r, s.lo, s.hi);
  }
  return paddedRange(values);
}

/** How a pair is drawn into a buffer: titles and the plots of the chosen view. */
const PAIR_DRAWING = {
  id: pairId,
  key: (pair, view) => `${pairId(pair)}|${view.physical}|${view.overlay}`,
  async render(root, pair, view) {
    root.classList.toggle("overlay", view.overlay);
    const bench = (t) => (t.source === "bench" ? " · bench run" : "");
    root.querySelector("[data-title='a']").textContent = `A · trajectory #${pair.a.trajectory_id} · region ${pair.a.region}${bench(pair.a)}`;
    root.querySelector("[data-title='b']").textContent = `B · trajectory #${pair.b.trajectory_id} · region ${pair.b.region}${bench(pair.b)}`;
    root.querySelector("[data-title='o']").textContent = `A #${pair.a.trajectory_id} (solid) and B #${pair.b.trajectory_id} (dashed) · region ${pair.a.region}`;
    const plots = [];
    for (const output of [1, 2]) {
      if (view.overlay) {
        plots.push([root.querySelector(`[data-plot='o${output}']`), overlayFigure(pair, output, { physical: view.physical })]);
        continue;
      }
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

function showVerdicts() {
  for (const button of document.querySelectorAll("[data-verdict]")) {
    button.setAttribute("aria-pressed", String(state.verdicts[button.dataset.verdict] === button.dataset.value));
  }
}

/** Put state.pair on screen: a swap when it is drawn ahead, else a draw of the front. */
async function show() {
  const pair = state.pair;
  for (const id of ["left-better", "right-better", "tie"]) $(id).disabled = !pair;
  $("empty").hidden = Boolean(pair);
  buffers.setVisible(Boolean(pair));
  state.verdicts = {};
  showVerdicts();
  if (!pair) return;
  const swapped = await buffers.show(pair, state);
  document.body.dataset.pair = pairId(pair);
  document.body.dataset.shownBy = swapped ? "swap" : "draw";
  document.body.dataset.renderedAt = String(performance.now());
}

let generation = 0; // bumped by every prepareNext; an older one gives up
let drawingBehind = Promise.resolve(); // draws into the back buffer, one at a time

/** Fetch the pair after the one on screen (a fresh one) and draw it behind. */
async function prepareNext(pairs) {
  const mine = ++generation;
  delete document.body.dataset.drawnAhead;
  state.next = null;
  if (!state.pair) return;
  const next = await pairs.fetch();
  await drawingBehind;
  if (mine !== generation || !next) return;
  const drawing = buffers.prepare(next, state);
  drawingBehind = drawing.catch(() => {}); // a failed draw must not block the next one
  await drawing;
  if (mine === generation) state.next = next;
  else delete document.body.dataset.drawnAhead;
}

async function advance(pairs, pair) {
  state.pair = pair;
  state.key = newClientKey();
  await show();
  prepareNext(pairs).catch((err) => pairs.report(err, "Drawing the next pair ahead"));
}

let choosing = false;

/** Record the choice (posted in the background) and show the next pair at once. */
async function choose(pairs, outcome) {
  if (!state.pair || choosing || pairs.expired) return;
  choosing = true;
  const chosenAt = performance.now();
  try {
    const { a, b } = state.pair;
    const verdicts = Object.keys(state.verdicts).length ? { ...state.verdicts } : null;
    pairs.post({ aId: a.trajectory_id, bId: b.trajectory_id, outcome, clientKey: state.key, verdicts });
    state.count += 1;
    $("compare-count").textContent = `Compared this session: ${state.count}`;
    const said = { a: "A better", b: "B better", tie: "tie" }[outcome];
    const per = verdicts ? ` (${Object.entries(verdicts).map(([k, v]) => `${k}: ${v}`).join(", ")})` : "";
    $("status").textContent = `Last choice: #${a.trajectory_id} vs #${b.trajectory_id}, ${said}${per} (sent in the background).`;
    await advance(pairs, state.next ?? (await pairs.fetch()));
    const ms = performance.now() - chosenAt;
    document.body.dataset.choiceMs = ms.toFixed(1);
    window.dispatchEvent(new CustomEvent("mpctune:compared", { detail: { ms } }));
  } catch (err) {
    pairs.report(err, "Next pair");
  } finally {
    choosing = false;
  }
}

function setVerdict(output, value) {
  state.verdicts[output] = state.verdicts[output] === value ? undefined : value;
  if (state.verdicts[output] === undefined) delete state.verdicts[output];
  showVerdicts();
}

async function redraw(pairs) {
  buffers.invalidateBack();
  await show();
  await prepareNext(pairs);
}

const VERDICT_KEYS = { 1: ["boost", "a"], 2: ["boost", "tie"], 3: ["boost", "b"], 4: ["egr", "a"], 5: ["egr", "tie"], 6: ["egr", "b"] };

function onKey(pairs, event) {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  const target = event.target;
  if (target instanceof HTMLElement && target.closest("input, select, textarea, #session-expired")) return;
  if (target instanceof HTMLElement && target.closest("button") && (event.key === "Enter" || event.key === " ")) return;
  if (event.key === "ArrowLeft") choose(pairs, "a");
  else if (event.key === "ArrowRight") choose(pairs, "b");
  else if (event.key === "=") choose(pairs, "tie");
  else if (event.key in VERDICT_KEYS) setVerdict(...VERDICT_KEYS[event.key]);
  else if (event.key === "o" || event.key === "O") toggleView(pairs);
  else if (event.key === "p" || event.key === "P") {
    $("physical").checked = !$("physical").checked;
    state.physical = $("physical").checked;
    redraw(pairs).catch((err) => pairs.report(err, "Drawing"));
  } else return;
  event.preventDefault();
}

function toggleView(pairs) {
  state.overlay = !state.overlay;
  $("view-toggle").setAttribute("aria-pressed", String(state.overlay));
  $("view-toggle").firstChild.textContent = state.overlay ? "Side by side " : "Overlay ";
  document.body.dataset.view = state.overlay ? "overlay" : "side";
  redraw(pairs).catch((err) => pairs.report(err, "Drawing"));
}

async function main({ api, me }) {
  const pairs = comparePairs(api, me, { onError: showError, onSent: () => {} });
  document.addEventListener("keydown", (event) => onKey(pairs, event));
  $("left-better").addEventListener("click", () => choose(pairs, "a"));
  $("right-better").addEventListener("click", () => choose(pairs, "b"));
  $("tie").addEventListener("click", () => choose(pairs, "tie"));
  $("view-toggle").addEventListener("click", () => toggleView(pairs));
  for (const button of document.querySelectorAll("[data-verdict]")) {
    button.addEventListener("click", () => setVerdict(button.dataset.verdict, button.dataset.value));
  }
  $("physical").addEventListener("change", () => {
    state.physical = $("physical").checked;
    redraw(pairs).catch((err) => pairs.report(err, "Drawing"));
  });
  document.body.dataset.view = "side";
  await advance(pairs, await pairs.fetch());
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Compare page"));
