// My labels: the signed-in calibrator's own grades (GET /labels, newest first) with a boost
// thumbnail of each response (GET /labelling/trajectories/{id}).  Re-grade deletes the old
// label and posts the new grade; undo deletes it (DELETE /labels/{id}).  Everything is read from
// the server on load, so the page shows the same after a reload.

import { PLOT_CONFIG, responseFigure } from "./plots.js";
import { el, fmt, newClientKey, showError, startPage } from "./shell.js";

const SHOWN = 60; // newest labels drawn with a thumbnail
const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });

function thumbnail(div, item) {
  const fig = responseFigure(item, 1, { title: "boost" });
  fig.layout.margin = { l: 36, r: 8, t: 22, b: 24 };
  fig.layout.annotations = [];
  fig.layout.xaxis.title = null;
  fig.layout.yaxis.title = null;
  fig.data = fig.data.map((d) => ({ ...d, text: undefined, mode: d.mode?.replace("+text", "") }));
  return window.Plotly.react(div, fig.data, fig.layout, { ...PLOT_CONFIG, staticPlot: true });
}

function card(api, label) {
  const when = new Date(label.created_at).toLocaleString();
  const grade = el("span", { class: "grade-big", text: fmt(label.grade) });
  const input = el("input", { type: "number", min: 0, max: 10, step: 0.5, value: label.grade,
    "aria-label": `New grade for trajectory #${label.trajectory_id}`, class: "regrade-input" });
  const status = el("span", { class: "hint", role: "status" });
  const thumb = el("div", { class: "thumb", role: "img", "aria-label": `Boost response of trajectory #${label.trajectory_id}` });
  const root = el("article", { class: "card label-card", "data-label-id": label.id, "data-trajectory-id": label.trajectory_id },
    el("div", { class: "row" }, grade, el("span", { text: `trajectory #${label.trajectory_id} · ${when}` })),
    thumb,
    el("div", { class: "row" }, input,
      el("button", { type: "button", class: "regrade", text: "Re-grade", onclick: () => regrade(api, root, input, grade, status) }),
      el("button", { type: "button", class: "undo", text: "Undo", onclick: () => undo(api, root, status) })),
    status);
  root.label = label;
  return { root, thumb };
}

async function regrade(api, root, input, gradeView, status) {
  const value = Number(input.value);
  if (!Number.isFinite(value) || value < 0 || value > 10) {
    status.textContent = "A grade is 0–10.";
    return;
  }
  try {
    const old = root.label;
    // The old label goes first: one person has one grade per response (a second is a 409).
    if (!root.classList.contains("undone")) await api.deleteLabel(old.id);
    root.classList.add("undone");
    const fresh = await api.submitLabel({ trajectoryId: old.trajectory_id, grade: value, clientKey: newClientKey() });
    root.label = fresh;
    root.dataset.labelId = fresh.id;
    root.classList.remove("undone");
    gradeView.textContent = fmt(fresh.grade);
    status.textContent = `Re-graded ${fmt(old.grade)} → ${fmt(fresh.grade)}.`;
  } catch (err) {
    showError(err, `Re-grade trajectory #${root.label.trajectory_id}`);
  }
}

async function undo(api, root, status) {
  if (root.classList.contains("undone")) return;
  try {
    await api.deleteLabel(root.label.id);
    root.classList.add("undone");
    status.textContent = "Undone (deleted). Re-grade to grade it again.";
  } catch (err) {
    showError(err, `Undo label #${root.label.id}`);
  }
}

async function main({ api, me }) {
  const labels = (await api.listLabels({ userId: me.id, kind: "human" }))
    .sort((a, b) => (a.created_at < b.created_at ? 1 : a.created_at > b.created_at ? -1 : b.id - a.id));
  $("status").textContent = labels.length ? `${labels.length} label(s).` : "You have not graded anything yet.";
  const cards = labels.slice(0, SHOWN).map((label) => card(api, label));
  $("labels").replaceChildren(...cards.map((c) => c.root));
  if (labels.length > SHOWN) {
    $("more").hidden = false;
    $("more").textContent = `${labels.length - SHOWN} older labels are not shown.`;
  }
  document.body.dataset.ready = "true";
  // Thumbnails after the list is usable, a few at a time.
  for (const c of cards) {
    const item = await api.trajectoryItem(c.root.label.trajectory_id).catch((err) => showError(err, "Thumbnail"));
    if (item) await thumbnail(c.thumb, item);
  }
  document.body.dataset.thumbnails = "true";
}

if (started) main(started).catch((err) => showError(err, "My labels"));
