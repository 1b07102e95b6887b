// Grade page: stacked boost / EGR plots of one response, graded 0–10 from the keyboard.
// Enter posts the grade in the background and shows the prefetched next response at once (it
// was drawn ahead into a hidden buffer); the time from Enter to the frame that shows the next
// plot is published as data-rendered-at / data-render-ms on <body> and as a window event
// "mpctune:rendered" {trajectoryId, ms, swapped}.

import { GradeBuffers } from "./grade-buffers.js";
import { GradingSession } from "./grade-session.js";
import { showRubric } from "./grade-rubric.js";
import { offerSignIn, showError, startPage } from "./shell.js";

const TEN_WINDOW_MS = 1000; // "1" then "0" within this many ms means 10

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "calibrator" });

function regionFromUrl() {
  const value = new URLSearchParams(window.location.search).get("region");
  return value === null || value === "" ? null : Number(value);
}

// busy: an action (grade, skip, undo, load) is running; action: its promise, so an expiry
// found meanwhile is shown once that action has finished moving the page.
const view = { physical: false, inputs: false, lastDigit: null, busy: false, action: null };
let reportError = showError; // main() routes 401s to the single sign-in offer

function setStatus(text) {
  $("status").textContent = text;
}

function showProgress(p) {
  if (!p) return;
  $("p-mine").textContent = p.graded_by_me;
  $("p-total").textContent = p.graded_total;
  $("p-needed").textContent = Math.max(0, p.needed_for_model);
}

function setGrade(session, value) {
  if (!session.current) return;
  const grade = Math.min(10, Math.max(0, Math.round(value * 2) / 2));
  session.setGrade(grade); // persisted: a reload keeps a chosen but unsent grade
  $("grade").value = String(grade);
  $("grade-value").textContent = String(grade);
  $("grade-value").classList.remove("unset");
}

function clearGrade() {
  $("grade-value").textContent = "–";
  $("grade-value").classList.add("unset");
  $("grade").value = "5";
}

function describe(item) {
  const bench = item.source === "bench";
  const parts = [`Trajectory #${item.trajectory_id}`, `region ${item.region}`];
  if (!bench) parts.push(item.source.replace("_", " "));
  $("meta").replaceChildren(parts.join(" · "));
  if (bench) {
    const badge = document.createElement("span");
    badge.className = "bench-run";
    badge.textContent = " · bench run (measured on the test bench; grey: the log as measured, line: denoised)";
    $("meta").append(badge);
  }
  if (item.probe) {
    const probe = document.createElement("span");
    probe.className = "probe";
    probe.textContent = " · repeat check";
    $("meta").append(probe);
  }
}

/** Resolves performance.now() at the next frame: when what was just put on screen is painted. */
function nextFrame() {
  return new Promise((resolve) => requestAnimationFrame(() => resolve(performance.now())));
}

/**
 * Show the current item (a buffer swap when it was drawn ahead, else a draw); publish when it
 * is on screen: data-rendered-at / data-render-ms on <body> and "mpctune:rendered".
 */
async function render(session, buffers, enterAt = null) {
  const current = session.current;
  $("empty").hidden = Boolean(current);
  buffers.setVisible(Boolean(current));
  if (!current) {
    $("meta").textContent = "No response to grade.";
    return;
  }
  describe(current.item);
  if (current.grade === null) clearGrade();
  else setGrade(session, current.grade);
  $("plots").classList.toggle("with-inputs", view.inputs);
  if (view.inputs && !Array.isArray(current.item.series.u)) setStatus("This response has no actuator inputs (synthetic).");
  const swapped = await buffers.show(current.item, view);
  const now = await nextFrame();
  document.body.dataset.trajectoryId = String(current.item.trajectory_id);
  document.body.dataset.renderedAt = String(now);
  if (enterAt !== null) {
    const ms = now - enterAt;
    document.body.dataset.renderMs = ms.toFixed(1);
    window.dispatchEvent(new CustomEvent("mpctune:rendered", { detail: { trajectoryId: current.item.trajectory_id, ms, swapped } }));
  }
}

/** Draw the first queued item into the back buffer, once the prefetch has it. */
function prepareNext(session, buffers) {
  const draw = () => buffers.prepare(session.queue[0], view).catch((err) => showError(err, "Drawing ahead"));
  const pending = session.prefetch();
  if (pending) pending.then(draw);
  else draw();
}

async function advance(session, buffers, enterAt, waitFor = null) {
  const item = await session.next(waitFor);
  session.show(item);
  await render(session, buffers, enterAt);
  if (!item) setStatus("Nothing left to grade.");
  prepareNext(session, buffers);
}

function guarded(what, action) {
  if (view.busy) return view.action;
  view.busy = true;
  view.action = (async () => {
    try {
      await action();
    } catch (err) {
      reportError(err, what);
    } finally {
      view.busy = false;
      view.action = null;
    }
  })();
  return view.action;
}

/** Resolves once no action is moving the page (at once when none is running). */
function settled() {
  return view.action ?? Promise.resolve();
}

function submitGrade(session, buffers) {
  const enterAt = performance.now();
  return guarded("Submit", async () => {
    if (!session.current) return;
    if (session.expired) {
      setStatus("Your session has expired: sign in again above; your grades are kept.");
      return;
    }
    if (session.current.grade === null) {
      setStatus("Choose a grade first (keys 0–9, T for 10, or the slider).");
      return;
    }
    const { grade, item } = session.current;
    const posted = session.submit();
    posted
      .then(() => setStatus(`Saved grade ${grade} for #${item.trajectory_id}.`))
      .catch(() => {
        $("p-session").textContent = session.gradedThisSession; // reported by the session
      });
    $("p-session").textContent = session.gradedThisSession;
    await advance(session, buffers, enterAt, posted);
  });
}

function skipItem(session, buffers) {
  return guarded("Skip", async () => {
    if (!session.current || session.expired) return;
    const id = session.current.item.trajectory_id;
    const skipped = session.skip();
    skipped.then(() => setStatus(`Skipped #${id}.`)).catch((err) => reportError(err, `Skip #${id}`));
    await advance(session, buffers, performance.now(), skipped);
  });
}

function undoLast(session, buffers) {
  return guarded("Undo", async () => {
    const entry = await session.undo();
    if (!entry) {
      setStatus("Nothing to undo.");
      return;
    }
    session.show(entry.item, entry.grade);
    $("p-session").textContent = session.gradedThisSession;
    setStatus(`Undid grade ${entry.grade} for #${entry.item.trajectory_id}; grade it again.`);
    await render(session, buffers);
    prepareNext(session, buffers);
  });
}

function toggleHelp() {
  const dialog = $("help");
  if (dialog.open) dialog.close();
  else dialog.showModal();
}

/** A keydown aimed at a form control is the control's own (not a grading shortcut). */
function ownedByControl(event) {
  const target = event.target;
  if (!(target instanceof HTMLElement)) return false;
  if (target === $("grade")) return event.key.startsWith("Arrow"); // the slider's own arrows
  // Enter / Space on a focused button or link activates that button, never "submit".
  if (target.closest("button, a[href], summary")) return event.key === "Enter" || event.key === " ";
  if (target.closest("select, input, textarea, [contenteditable='true']")) {
    // Typed digits must neither grade nor change the control (a select's type-ahead would
    // change the region filter); everything else is the control's.
    if (/^[0-9]$/.test(event.key) && target instanceof HTMLSelectElement) event.preventDefault();
    return true;
  }
  return false;
}

function onDigit(session, digit) {
  const now = performance.now();
  const last = view.lastDigit;
  view.lastDigit = { digit, at: now };
  if (digit === 0 && last && last.digit === 1 && now - last.at <= TEN_WINDOW_MS) {
    setGrade(session, 10);
    view.lastDigit = null;
  } else {
    setGrade(session, digit);
  }
}

function onKey(session, buffers, event) {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  if ($("help").open && event.key !== "?") return;
  const key = event.key;
  if (/^[0-9]$/.test(key)) onDigit(session, Number(key));
  else if (key === "t" || key === "T") setGrade(session, 10);
  else if (key === "ArrowUp" || key === "ArrowRight") setGrade(session, (session.current?.grade ?? 5) + 0.5);
  else if (key === "ArrowDown" || key === "ArrowLeft") setGrade(session, (session.current?.grade ?? 5) - 0.5);
  else if (key === "Enter") submitGrade(session, buffers);
  else if (key === "s" || key === "S") skipItem(session, buffers);
  else if (key === "u" || key === "U") undoLast(session, buffers);
  else if (key === "?") toggleHelp();
  else if (key === "p" || key === "P") { $("physical").checked = !$("physical").checked; onToggle(session, buffers); }
  else if (key === "a" || key === "A") { $("inputs").checked = !$("inputs").checked; onToggle(session, buffers); }
  else return;
  event.preventDefault();
}

function onToggle(session, buffers) {
  view.physical = $("physical").checked;
  view.inputs = $("inputs").checked;
  buffers.invalidateBack();
  render(session, buffers)
    .then(() => prepareNext(session, buffers))
    .catch((err) => showError(err, "Drawing"));
}

async function main({ api, me }) {
  let session = null;
  const onError = (err, what) => {
    // An expired token is reported once, by the sign-in offer, not once per request.
    if (err && err.status === 401 && session) session.noteExpired(err);
    else showError(err, what);
  };
  reportError = onError;
  session = new GradingSession(api, {
    region: regionFromUrl(),
    onError,
    onProgress: showProgress,
    onExpired: (err) => expired(session, buffers, api, me, err),
  }, { storageKey: `mpctune.grade.${me.id}` });
  const buffers = new GradeBuffers([$("buffer-0"), $("buffer-1"), $("buffer-2")]);
  document.addEventListener("keydown", (event) => {
    if (ownedByControl(event)) return;
    onKey(session, buffers, event);
  });
  $("grade").addEventListener("input", () => setGrade(session, Number($("grade").value)));
  $("submit").addEventListener("click", () => submitGrade(session, buffers));
  $("skip").addEventListener("click", () => skipItem(session, buffers));
  $("undo").addEventListener("click", () => undoLast(session, buffers));
  $("help-button").addEventListener("click", toggleHelp);
  $("physical").addEventListener("change", () => onToggle(session, buffers));
  $("inputs").addEventListener("change", () => onToggle(session, buffers));
  $("region").value = session.region === null ? "" : String(session.region);
  $("region").addEventListener("change", () => changeRegion(session, buffers));
  $("reload").addEventListener("click", () => guarded("Load", () => advance(session, buffers, null)));
  showRubric(api, me).catch((err) => onError(err, "Rubric"));
  await guarded("Load", async () => {
    const restored = await session.restore().catch((err) => {
      onError(err, "Restoring the response you were grading");
      return false;
    });
    $("p-session").textContent = session.gradedThisSession;
    if (restored) {
      await render(session, buffers);
      setStatus(`Restored #${session.current.item.trajectory_id}${session.current.grade === null ? "" : ` with your grade ${session.current.grade}`} (not sent yet).`);
      prepareNext(session, buffers);
    } else if (!session.restoreLater) {
      await advance(session, buffers, null);
    } // else: the saved response comes back once signed in again (it must not be replaced)
    // Grades kept from an expired session: send them now (a 401 offers the sign-in again).
    if (session.outbox.length) session.resume().then((n) => setStatus(`${n} waiting grade(s) sent.`), () => {});
  });
  document.body.dataset.ready = "true";
}

/** The region filter applies in place: no reload, the queue is refilled for that region. */
function changeRegion(session, buffers) {
  const value = $("region").value;
  const url = new URL(window.location.href);
  if (value === "") url.searchParams.delete("region");
  else url.searchParams.set("region", value);
  window.history.replaceState(null, "", url.toString());
  session.region = value === "" ? null : Number(value);
  session.queue = [];
  session.exhausted = false;
  session.prefetchWorks = true;
  buffers.invalidateBack();
  guarded("Load", () => advance(session, buffers, null));
}

/**
 * A 401: stop, keep every unsent grade, offer a sign-in in place, then resume sending.
 * `session.expired` is already set, so no grade from now on moves the page; a move begun
 * before (the grade whose POST found the expiry) finishes first, and only then is the box
 * shown, so what is on screen when it appears stays there.
 */
function expired(session, buffers, api, me, err) {
  settled().then(() => offerExpired(session, buffers, api, me, err));
}

function offerExpired(session, buffers, api, me, err) {
  if (!session.expired) return; // signed in again meanwhile
  document.body.dataset.expired = "true";
  setStatus("Session expired: nothing moves on until you sign in again; your grades are kept.");
  if (!session.current) $("meta").textContent = "Sign in again to load the response you were grading.";
  offerSignIn({
    me,
    detail: () => `${session.outbox.length} grade(s) waiting to be sent. ${err?.detail ?? ""}`.trim(),
    onSignedIn: async (token) => {
      api.token = token;
      const sent = await session.resume();
      delete document.body.dataset.expired;
      setStatus(`Signed in again; ${sent} waiting grade(s) sent.`);
      if (!session.current && (await session.restoreCurrent())) {
        await render(session, buffers);
        prepareNext(session, buffers);
      } else if (!session.current) await guarded("Load", () => advance(session, buffers, null));
      else prepareNext(session, buffers);
    },
  });
}

if (started) main(started).catch((err) => showError(err, "Grade page"));
