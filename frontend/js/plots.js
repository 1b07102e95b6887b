// Plot construction for step responses (grade, compare and controller pages) on plotly.js,
// served by the app at /vendor/plotly.min.js and loaded as the global `Plotly`.
// Readable without colour: every series has its own line style or marker symbol and a label.

export const PLOT_CONFIG = Object.freeze({ displayModeBar: false, responsive: true, scrollZoom: false });

const INK = "#1b1f24";
const RESPONSE_COLOR = ["#0b5cad", "#a3410f"];
const MEASURED_COLOR = "#b9b9b9"; // a bench run's log before denoising, drawn behind its response
const BAND_FILL = "rgba(90, 90, 90, 0.13)";
const PRE_STEP = 0.25; // s of the reference drawn before the step at t = 0

/** Plot text size: larger on large monitors (matches the stylesheet's breakpoint). */
export function baseFont() {
  const wide = typeof window !== "undefined" && window.innerWidth >= 1800;
  return { size: wide ? 14 : 12 };
}

/** What each output is called and how its physical values are scaled for display. */
export const OUTPUTS = Object.freeze({
  1: { key: "y1", name: "Boost pressure p_im", short: "boost", unit: "kPa", scale: 1e-3, tags: ["y1", "boost", "p_im", "pim"] },
  2: { key: "y2", name: "EGR rate", short: "EGR", unit: "%", scale: 100, tags: ["y2", "egr", "f_egr", "xegr"] },
});

const MARKER_KINDS = Object.freeze([
  { kind: "overshoot", words: ["overshoot"], symbol: "triangle-up", label: "overshoot" },
  { kind: "undershoot", words: ["undershoot"], symbol: "triangle-down", label: "undershoot" },
  { kind: "settling", words: ["settling", "settle"], symbol: "line-ns", label: "settling" },
]);

/**
 * The features of one output by kind, e.g. {overshoot: {value, unit, name}}.  Feature names are
 * matched loosely (output tag + kind word) so the page keeps working across feature-set versions.
 */
export function outputFeatures(features, output) {
  const found = {};
  if (!features || !Array.isArray(features.names)) return found;
  const tags = OUTPUTS[output].tags;
  const otherTags = OUTPUTS[output === 1 ? 2 : 1].tags;
  features.names.forEach((rawName, i) => {
    const name = String(rawName).toLowerCase();
    const mine = tags.some((t) => name.includes(t)) || name.endsWith(`_${output}`) || name.endsWith(`${output}`);
    const theirs = otherTags.some((t) => name.includes(t));
    if (!mine || theirs) return;
    for (const k of MARKER_KINDS) {
      if (k.words.some((w) => name.includes(w)) && !(k.kind in found)) {
        found[k.kind] = { value: features.values[i], unit: features.units?.[i] ?? "", name: rawName };
      }
    }
  });
  return found;
}

function formatFeature(f) {
  if (f.value === null || f.value === undefined || !Number.isFinite(f.value)) return "n/a";
  const unit = f.unit && f.unit !== "-" ? ` ${f.unit}` : "";
  return `${Number(f.value.toPrecision(3))}${unit}`;
}

/** The settling band the server's feature code measured for `output` (1|2), or null. */
export function settlingBand(item, output) {
  const bands = item && Array.isArray(item.settling) ? item.settling : null;
  return bands ? bands.find((b) => b.output === OUTPUTS[output].key) ?? null : null;
}

/**
 * Series of one output in the chosen units: {t, y, ref, lo, hi, y0, r, final, tailStart, sse}.
 * With `band` (an entry of item.settling) the band is the feature code's: centred on the final
 * value with its half-width; without one (older servers) it is ±1 % around the reference.
 */
export function outputSeries(series, output, physical, band = null) {
  const o = OUTPUTS[output];
  const t = series.t;
  const centre = band ? band.centre : 1;
  const half = band ? band.half_width : 0.01;
  const extra = { final: band ? band.centre : null, tailStart: band ? band.tail_start : null, sse: band ? band.steady_state_error : null };
  const measured = series[`${o.key}_measured`] ?? null; // bench runs: the log before denoising
  if (!physical) {
    return { t, y: series[o.key], measured, y0: 0, r: 1, lo: centre - half, hi: centre + half, unit: "normalised", ...extra };
  }
  const y = series[`${o.key}_phys`].map((v) => v * o.scale);
  const y0 = series.y0_phys[output - 1] * o.scale;
  const r = series.r_phys[output - 1] * o.scale;
  const toPhys = (v) => y0 + v * (r - y0); // normalised → displayed units
  const width = half * Math.abs(r - y0);
  if (extra.final !== null) extra.final = toPhys(extra.final);
  return { t, y, measured: measured && measured.map(toPhys), y0, r, lo: toPhys(centre) - width, hi: toPhys(centre) + width, unit: o.unit, ...extra };
}

function argExtreme(values, better) {
  let best = 0;
  for (let i = 1; i < values.length; i += 1) if (better(values[i], values[best])) best = i;
  return best;
}

/** Marker traces for overshoot / undershoot (placed at the extreme) and settling time. */
function markerTraces(item, output, s, range) {
  const feats = outputFeatures(item.features, output);
  const traces = [];
  const up = s.r >= s.y0; // direction of the step in displayed units
  const peakIdx = argExtreme(s.y, up ? (a, b) => a > b : (a, b) => a < b);
  const dipIdx = argExtreme(s.y, up ? (a, b) => a < b : (a, b) => a > b);
  const point = (kind, idx, symbol, text, position) => ({
    type: "scatter", mode: "markers+text", x: [s.t[idx]], y: [s.y[idx]], name: kind,
    text: [text], textposition: position, textfont: { size: 11, color: INK },
    marker: { symbol, size: 11, color: INK, line: { width: 1, color: "#fff" } },
    hovertemplate: `${text}<extra></extra>`, showlegend: false, cliponaxis: false,
  });
  if (feats.overshoot && feats.overshoot.value > 0) {
    traces.push(point("overshoot", peakIdx, "triangle-up", `overshoot ${formatFeature(feats.overshoot)}`, "top right"));
  }
  if (feats.undershoot && feats.undershoot.value > 0) {
    traces.push(point("undershoot", dipIdx, "triangle-down", `undershoot ${formatFeature(feats.undershoot)}`, "bottom right"));
  }
  const ts = feats.settling?.value;
  const tEnd = s.t[s.t.length - 1];
  if (feats.settling && Number.isFinite(ts)) {
    const settled = ts <= tEnd;
    const x = settled ? ts : tEnd;
    traces.push({
      type: "scatter", mode: "lines+text", x: [x, x, x], y: [range[0], (range[0] + range[1]) / 2, range[1]],
      name: "settling time", line: { color: INK, width: 1.5, dash: "dashdot" }, showlegend: false,
      text: ["", settled ? `settled ${formatFeature(feats.settling)}` : "not settled", ""],
      textposition: settled ? "middle right" : "middle left", textfont: { size: 11, color: INK },
      hovertemplate: `settling time ${formatFeature(feats.settling)}<extra></extra>`,
    });
  }
  return traces;
}

/** A y range covering the response, the reference and the band, with room for labels. */
export function paddedRange(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  if (!Number.isFinite(lo)) return [0, 1];
  // Extra headroom above for the overshoot label, below for the undershoot label.
  const span = Math.max(hi - lo, 1e-6);
  return [lo - 0.1 * span, hi + 0.14 * span];
}

/** Least half-height of the shaded band, as a fraction of the y range: a ±1 % band is a few
 * pixels high on a typical plot, so its shading is widened to stay visible (the dotted edges
 * stay at the exact band). */
export const MIN_BAND_SHADE = 0.03;

/** Final-value line over the tail and the steady-state error marker (reference ↔ final). */
function finalValueTraces(s, physical, o, tEnd) {
  if (s.final === null || !Number.isFinite(s.final)) return [];
  const traces = [{
    type: "scatter", mode: "lines+text", x: [s.tailStart ?? tEnd, tEnd], y: [s.final, s.final], name: "final value",
    line: { color: "#444", width: 1.5 }, showlegend: false, cliponaxis: false,
    // Label at the right end, drawn leftward so it stays inside narrow plots.
    text: ["", `final value ${Number(s.final.toPrecision(3))}${physical ? " " + o.unit : ""}`],
    textposition: (s.final < s.r) === (s.r >= s.y0) ? "bottom left" : "top left",
    textfont: { size: 10, color: "#444" }, hovertemplate: "final value %{y:.4g}<extra></extra>",
  }];
  if (s.sse > 0) {
    const x = tEnd - 0.03 * (tEnd + PRE_STEP);
    traces.push({
      type: "scatter", mode: "lines+markers+text", x: [x, x], y: [s.r, s.final], name: "steady-state error",
      line: { color: "#9b1c1c", width: 2 }, // Arrow heads pointing outward: the higher end up, the lower end down.
      marker: { symbol: s.final < s.r ? ["triangle-up", "triangle-down"] : ["triangle-down", "triangle-up"], size: 8, color: "#9b1c1c" },
      text: ["", `steady-state error ${Number(s.sse.toPrecision(3))} %`], textposition: "middle left",
      textfont: { size: 11, color: "#9b1c1c" }, showlegend: false, cliponaxis: false,
      hovertemplate: `steady-state error ${Number(s.sse.toPrecision(3))} %<extra></extra>`,
    });
  }
  return traces;
}

/**
 * Figure of one output of a labelling Item.  The settling band, final-value line and
 * steady-state error marker are the ones the settling-time and steady-state-error features
 * were measured with (`item.settling`, from mpctune.features.settling).
 * @param {object} item Item of GET /labelling/next
 * @param {1|2} output 1 = boost (y1), 2 = EGR rate (y2)
 * @param {{physical?: boolean, yRange?: number[]|null, title?: string}} options
 */
export function responseFigure(item, output, { physical = false, yRange = null, title = null } = {}) {
  const band = settlingBand(item, output);
  const s = outputSeries(item.series, output, physical, band);
  const o = OUTPUTS[output];
  const tEnd = s.t[s.t.length - 1];
  const range = yRange ?? paddedRange([...s.y, ...(s.measured ?? []), s.y0, s.r, s.lo, s.hi]);
  const mid = (s.lo + s.hi) / 2;
  const shade = Math.max((s.hi - s.lo) / 2, MIN_BAND_SHADE * (range[1] - range[0]));
  const pct = `±${Number(((band ? band.half_width : 0.01) * 100).toPrecision(2))} %`;
  const data = [
    { type: "scatter", mode: "lines", x: [-PRE_STEP, 0, 0, tEnd], y: [s.y0, s.y0, s.r, s.r], name: "reference",
      line: { color: INK, width: 1.5, dash: "dash" }, hoverinfo: "skip" },
    ...(s.measured ? [{ type: "scatter", mode: "lines", x: s.t, y: s.measured, name: `${o.short} measured`,
      line: { color: MEASURED_COLOR, width: 1 }, hoverinfo: "skip" }] : []),
    { type: "scatter", mode: "lines", x: s.t, y: s.y, name: `${o.short} response`,
      line: { color: RESPONSE_COLOR[output - 1], width: 2.5 },
      hovertemplate: `t=%{x:.2f} s<br>${o.short}=%{y:.4g} ${physical ? o.unit : ""}<extra></extra>` },
    ...finalValueTraces(s, physical, o, tEnd),
    ...markerTraces(item, output, s, range),
  ];
  const layout = {
    title: { text: title ?? `${o.name} (${physical ? o.unit : "normalised"})`, font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 64, r: 16, t: 34, b: 40 },
    xaxis: { title: { text: "time [s]" }, range: [-PRE_STEP, tEnd], zeroline: false },
    yaxis: { title: { text: physical ? `${o.short} [${o.unit}]` : `${o.short} [–]` }, range, zeroline: false },
    shapes: [
      { type: "rect", xref: "x", yref: "y", x0: 0, x1: tEnd, y0: mid - shade, y1: mid + shade, fillcolor: BAND_FILL, line: { width: 0 }, layer: "below", name: "settling band" },
      { type: "line", xref: "x", yref: "y", x0: 0, x1: tEnd, y0: s.lo, y1: s.lo, line: { color: "#555", width: 1, dash: "dot" } },
      { type: "line", xref: "x", yref: "y", x0: 0, x1: tEnd, y0: s.hi, y1: s.hi, line: { color: "#555", width: 1, dash: "dot" } },
    ],
    annotations: [
      { xref: "paper", yref: "y", x: 0.99, y: mid + shade, xanchor: "right", yanchor: "bottom", showarrow: false,
        text: band ? `${pct} settling band around the final value` : `${pct} band`, font: { size: 10, color: "#444" } },
    ],
    showlegend: false,
    font: baseFont(),
    uirevision: `${output}-${physical}`,
    paper_bgcolor: "#fff", plot_bgcolor: "#fff",
  };
  return { data, layout };
}

/** Figure of the actuator inputs of an Item (throttle, EGR valve, VGT in % open). */
export function inputsFigure(item) {
  const names = ["throttle", "EGR valve", "VGT"];
  const dashes = ["solid", "dash", "dot"];
  const colors = ["#2d6a2d", "#6b3fa0", "#8a5a00"];
  const u = item.series.u ?? [];
  const data = u.map((values, i) => ({
    type: "scatter", mode: "lines", x: item.series.t, y: values, name: names[i],
    line: { width: 2, dash: dashes[i], color: colors[i] },
  }));
  const layout = {
    title: { text: "Actuator inputs (% open)", font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 64, r: 16, t: 34, b: 40 },
    xaxis: { title: { text: "time [s]" } },
    yaxis: { title: { text: "% open" } },
    legend: { orientation: "h", x: 1, xanchor: "right", y: 1.12 },
    font: baseFont(),
    paper_bgcolor: "#fff", plot_bgcolor: "#fff",
  };
  return { data, layout };
}

/**
 * Plotly.react every (div, figure) pair; resolves when all are drawn.  Plotly sizes an
 * autosized plot once, so a plot whose box changed since (e.g. a third plot was shown
 * below it) is resized to its box.
 */
export function drawAll(pairs) {
  return Promise.all(
    pairs.map(async ([div, fig]) => {
      await window.Plotly.react(div, fig.data, fig.layout, PLOT_CONFIG);
      const full = div._fullLayout;
      if (full && (Math.abs(full.height - div.clientHeight) > 1 || Math.abs(full.width - div.clientWidth) > 1)) {
        await window.Plotly.Plots.resize(div);
      }
    }),
  );
}

const OVERLAY_SIDES = Object.freeze([
  { key: "a", label: "A", dash: "solid", color: "#0b5cad", symbol: "circle" },
  { key: "b", label: "B", dash: "dash", color: "#a3410f", symbol: "diamond" },
]);

/**
 * Figure of one output of a pair on one plot: A solid, B dashed, reference dotted, each side's
 * final value (from item.settling) as a short line and its settling time as a marker.
 * @param {{a: object, b: object}} pair Pair of GET /labelling/pair
 * @param {1|2} output
 * @param {{physical?: boolean}} options
 */
export function overlayFigure(pair, output, { physical = false } = {}) {
  const o = OUTPUTS[output];
  const sides = OVERLAY_SIDES.map((side) => ({ side, item: pair[side.key], s: outputSeries(pair[side.key].series, output, physical, settlingBand(pair[side.key], output)) }));
  const tEnd = Math.max(...sides.map(({ s }) => s.t[s.t.length - 1]));
  const range = paddedRange(sides.flatMap(({ s }) => [...s.y, s.y0, s.r, s.lo, s.hi]));
  const ref = sides[0].s;
  const data = [
    { type: "scatter", mode: "lines", x: [-PRE_STEP, 0, 0, tEnd], y: [ref.y0, ref.y0, ref.r, ref.r], name: "reference",
      line: { color: INK, width: 1.5, dash: "dot" }, hoverinfo: "skip" },
  ];
  for (const { side, item, s } of sides) {
    data.push({ type: "scatter", mode: "lines", x: s.t, y: s.y, name: `${side.label} #${item.trajectory_id}`,
      line: { color: side.color, width: 2.5, dash: side.dash },
      hovertemplate: `${side.label}: t=%{x:.2f} s, ${o.short}=%{y:.4g}<extra></extra>` });
    if (s.final !== null) {
      data.push({ type: "scatter", mode: "lines", x: [s.tailStart ?? tEnd, tEnd], y: [s.final, s.final], name: `${side.label} final value`,
        line: { color: side.color, width: 1 }, hovertemplate: `${side.label} final value %{y:.4g}<extra></extra>`, showlegend: false });
    }
    const ts = outputFeatures(item.features, output).settling?.value;
    if (Number.isFinite(ts) && ts <= tEnd) {
      const at = s.t.findIndex((t) => t >= ts);
      data.push({ type: "scatter", mode: "markers", x: [ts], y: [s.y[Math.max(0, at)]], name: `${side.label} settled`,
        marker: { symbol: side.symbol, size: 9, color: side.color, line: { width: 1, color: "#fff" } },
        hovertemplate: `${side.label} settled ${Number(ts.toPrecision(3))} s<extra></extra>`, showlegend: false });
    }
  }
  const layout = {
    title: { text: `${o.name}: A solid, B dashed (${physical ? o.unit : "normalised"})`, font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 64, r: 16, t: 34, b: 64 },
    xaxis: { title: { text: "time [s]" }, range: [-PRE_STEP, tEnd], zeroline: false },
    yaxis: { title: { text: physical ? `${o.short} [${o.unit}]` : `${o.short} [–]` }, range, zeroline: false },
    legend: { orientation: "h", x: 0, xanchor: "left", y: -0.18, yanchor: "top" },
    showlegend: true,
    font: baseFont(),
    paper_bgcolor: "#fff", plot_bgcolor: "#fff",
  };
  return { data, layout };
}
