// The grade page's session on top of LabellingSession: what survives a reload and an expired
// token.  The item on screen with its chosen-but-unsent grade, the undo history and the grades
// not yet stored are kept in sessionStorage (this tab), so a reload shows the same response
// with the same grade and U still undoes.  A 401 on a grade does not lose it: the grade waits
// in the outbox (persisted) until the calibrator signs in again, then is sent with its
// original client_key (idempotent, so a grade that did reach the server is not doubled).

import { LabellingSession } from "./labelling.js";

const HISTORY_KEPT = 50; // undo depth kept across reloads

export class GradingSession extends LabellingSession {
  /**
   * @param {import("./api.js").ApiClient} api
   * @param {object} hooks LabellingSession hooks plus `onExpired(err)` (a 401 was answered)
   * @param {{storageKey: string, storage?: Storage}} persistence
   */
  constructor(api, hooks, { storageKey, storage = window.sessionStorage }) {
    super(api, hooks);
    this.onExpired = hooks.onExpired ?? (() => {});
    this.storageKey = storageKey;
    this.storage = storage;
    this.outbox = []; // [{trajectoryId, grade, clientKey, timeTakenMs}] not stored yet
    this.restoreLater = null; // {trajectoryId, grade, clientKey} saved but not on screen yet
    this.pendingUndo = null; // the chain of background DELETEs of undone grades
    this.expired = false;
  }

  /** Ids not to be handed out now (restored history entries carry only their id). */
  busyIds() {
    const ids = this.queue.map((q) => q.trajectory_id);
    if (this.current) ids.push(this.current.item.trajectory_id);
    for (const h of this.history.slice(-5)) ids.push(h.trajectoryId);
    return ids;
  }

  /** Save what a reload must keep: item on screen + chosen grade, history, outbox. */
  persist() {
    const current = this.current
      ? { trajectoryId: this.current.item.trajectory_id, grade: this.current.grade, clientKey: this.current.clientKey }
      : this.restoreLater; // a saved item not fetched yet (e.g. the token had expired)
    const history = this.history.slice(-HISTORY_KEPT).map((h) => ({
      trajectoryId: h.trajectoryId, grade: h.grade, labelId: h.label?.id ?? null, clientKey: h.clientKey,
    }));
    const state = { current, history, outbox: this.outbox, graded: this.gradedThisSession, region: this.region };
    this.storage.setItem(this.storageKey, JSON.stringify(state));
  }

  /** The saved state of this tab, or null (none, or saved for another region filter). */
  saved() {
    try {
      const state = JSON.parse(this.storage.getItem(this.storageKey) ?? "null");
      return state && state.region === this.region ? state : null;
    } catch {
      return null;
    }
  }

  /**
   * Restore a saved state: history and outbox at once, the item that was on screen fetched
   * again (GET /labelling/trajectories/{id}) with its chosen grade.  Resolves true when an
   * item was restored onto the screen.
   */
  async restore() {
    const state = this.saved();
    if (!state) return false;
    this.history = (state.history ?? []).map((h) => ({
      item: null, trajectoryId: h.trajectoryId, grade: h.grade, clientKey: h.clientKey,
      label: h.labelId === null ? null : { id: h.labelId }, promise: null,
    }));
    this.outbox = state.outbox ?? [];
    this.gradedThisSession = state.graded ?? this.history.length;
    this.restoreLater = state.current ?? null;
    return this.restoreCurrent();
  }

  /** Fetch and put back the saved item on screen (kept for later when the fetch fails). */
  async restoreCurrent() {
    const saved = this.restoreLater;
    if (!saved) return false;
    const item = await this.api.trajectoryItem(saved.trajectoryId);
    this.restoreLater = null;
    this.current = { item, clientKey: saved.clientKey, shownAt: performance.now(), grade: saved.grade };
    return true;
  }

  show(item, grade = null) {
    super.show(item, grade);
    this.persist();
  }

  setGrade(grade) {
    if (!this.current) return;
    this.current.grade = grade;
    this.persist();
  }

  /** Post the current grade in the background; a 401 keeps it in the outbox. */
  submit() {
    const { item, clientKey, shownAt, grade } = this.current;
    const entry = { item, trajectoryId: item.trajectory_id, grade, clientKey, label: null, promise: null };
    const body = { trajectoryId: item.trajectory_id, grade, clientKey, timeTakenMs: performance.now() - shownAt };
    this.history.push(entry);
    this.gradedThisSession += 1;
    if (this.expired) {
      this.outbox.push(body); // no request can succeed until the calibrator signs in again
      entry.promise = Promise.resolve(null);
    } else {
      // After an undo the DELETE goes first, so a re-grade never meets the old label.
      entry.promise = this.pendingUndo ? this.pendingUndo.then(() => this.#post(entry, body)) : this.#post(entry, body);
    }
    this.persist();
    return entry.promise;
  }

  #post(entry, body) {
    return this.api.submitLabel(body).then(
      (label) => {
        entry.label = label;
        this.persist();
        return label;
      },
      (err) => {
        if (err && err.status === 401) {
          this.outbox.push(body);
          this.#expire(err);
          this.persist();
          return null;
        }
        if (entry.undone) throw err; // undone meanwhile: it is on screen again already
        this.history = this.history.filter((h) => h !== entry);
        this.gradedThisSession -= 1;
        // 409: graded already (in another session of yours); grading it again cannot succeed.
        const again = !(err && err.status === 409);
        if (again) this.queue.unshift(entry.item);
        this.persist();
        const what = again ? "it is queued again" : "you graded it already";
        this.onError(err, `Grade ${entry.grade} for trajectory #${entry.trajectoryId} was not saved; ${what}`);
        throw err;
      },
    );
  }

  #expire(err) {
    if (!this.expired) {
      this.expired = true;
      this.onExpired(err);
    }
  }

  /** Note an expired token seen by any request of this page (prefetch, skip, undo). */
  noteExpired(err) {
    this.#expire(err);
  }

  /**
   * After a new sign-in: send the outbox in order with the original client keys; resolves the
   * number sent.  Stops (still expired) at the first 401.
   */
  async resume() {
    // Still expired until a request succeeds: a grade typed meanwhile waits in the outbox.
    let sent = 0;
    while (this.outbox.length) {
      const body = this.outbox[0];
      let label;
      try {
        label = await this.api.submitLabel(body);
      } catch (err) {
        if (err && err.status === 401) this.#expire(err);
        else this.onError(err, `Grade ${body.grade} for trajectory #${body.trajectoryId} was not saved`);
        this.persist();
        throw err;
      }
      this.outbox.shift();
      this.expired = false;
      const entry = this.history.find((h) => h.clientKey === body.clientKey);
      if (entry) entry.label = label;
      sent += 1;
      this.persist();
    }
    this.expired = false;
    return sent;
  }

  /**
   * Undo the last grade and resolve {item, grade} to show again at once: an unsent grade
   * leaves the outbox; a stored one is deleted in the background (DELETE /labels/{id}), and a
   * grade posted next waits for that DELETE.  A DELETE that fails is reported and the grade
   * goes back into the history (so U tries again).
   */
  async undo() {
    const entry = this.history.pop();
    if (!entry) return null;
    entry.undone = true;
    const waiting = this.outbox.findIndex((b) => b.clientKey === entry.clientKey);
    if (waiting >= 0) {
      this.outbox.splice(waiting, 1);
    } else {
      const previous = this.pendingUndo ?? Promise.resolve();
      this.pendingUndo = previous
        .then(async () => {
          const label = entry.label ?? (entry.promise ? await entry.promise.catch(() => null) : null);
          if (label) await this.api.deleteLabel(label.id);
        })
        .catch((err) => {
          entry.undone = false;
          this.history.push(entry);
          this.gradedThisSession += 1;
          this.persist();
          if (err && err.status === 401) this.#expire(err);
          else this.onError(err, `Undo of grade ${entry.grade} for #${entry.trajectoryId} failed; that grade is still stored`);
        });
    }
    this.gradedThisSession -= 1;
    if (this.current) this.queue.unshift(this.current.item);
    this.persist();
    const item = entry.item ?? (await this.api.trajectoryItem(entry.trajectoryId));
    return { item, grade: entry.grade };
  }

  /** Resolves once every background undo has reached the server. */
  settled() {
    return this.pendingUndo ?? Promise.resolve();
  }
}
