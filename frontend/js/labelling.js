// The grading session's state: the item on screen, a prefetched queue, and the history of
// submitted grades for undo.  Grades are posted in the background so the next response is
// drawn at once; a failed post puts its item back in front of the queue and is reported.

import { newClientKey } from "./shell.js";

const PREFETCH = 2; // items kept ready behind the one on screen
const SESSION_KEY = "mpctune.labelling-session";

/**
 * This tab's labelling session id (kept in sessionStorage: a reload keeps it, another tab
 * has its own).  The server leases every response it hands out to the session asking, so
 * two tabs never show the same response and a reloaded tab gets back what it held.
 */
export function tabSession(storage = globalThis.sessionStorage) {
  if (!storage) return null;
  let id = storage.getItem(SESSION_KEY);
  if (!id) {
    id = newClientKey().replaceAll(/[^A-Za-z0-9_-]/g, "");
    storage.setItem(SESSION_KEY, id);
  }
  return id;
}

export class LabellingSession {
  /**
   * @param {import("./api.js").ApiClient} api
   * @param {{region?: number|null, onError: (err: unknown, what: string) => void, onProgress: (p: object) => void}} hooks
   */
  constructor(api, { region = null, onError, onProgress }) {
    this.api = api;
    this.region = region;
    this.onError = onError;
    this.onProgress = onProgress;
    this.current = null; // {item, clientKey, shownAt, grade}
    this.queue = [];
    this.history = []; // [{item, grade, promise, label}]
    this.gradedThisSession = 0;
    this.exhausted = false;
    this.prefetchWorks = true; // false once the server hands out the item on screen again
    this.inflight = null;
    this.sessionId = tabSession();
  }

  /** Ids on screen, queued or just graded: what the next fetch must not return. */
  busyIds() {
    const ids = this.queue.map((q) => q.trajectory_id);
    if (this.current) ids.push(this.current.item.trajectory_id);
    for (const h of this.history.slice(-5)) ids.push(h.item.trajectory_id);
    return ids;
  }

  async fetchOne() {
    const exclude = this.busyIds();
    const item = await this.api.nextItem({ region: this.region, exclude, session: this.sessionId });
    if (item === null) {
      this.exhausted = true;
      return null;
    }
    this.onProgress(item.progress);
    if (exclude.includes(item.trajectory_id)) {
      this.prefetchWorks = false;
      return null;
    }
    this.exhausted = false;
    return item;
  }

  wantsMore() {
    return this.prefetchWorks && !this.exhausted && this.queue.length < PREFETCH;
  }

  /** Fill the queue in the background (one request at a time). */
  prefetch() {
    if (this.inflight || !this.prefetchWorks || this.exhausted || this.queue.length >= PREFETCH) return this.inflight;
    this.inflight = this.fetchOne()
      .then((item) => {
        if (item) this.queue.push(item);
      })
      .catch((err) => this.onError(err, "Prefetching the next response"))
      .finally(() => {
        this.inflight = null;
        document.body.dataset.prefetched = String(this.queue.length);
        document.body.dataset.prefetchWorks = String(this.prefetchWorks);
        if (this.wantsMore()) this.prefetch();
      });
    return this.inflight;
  }

  /** The next item to show: a queued one at once, or (await) a fresh one; null when none. */
  async next(waitFor = null) {
    if (this.queue.length === 0 && this.inflight) await this.inflight;
    if (this.queue.length > 0) {
      const item = this.queue.shift();
      document.body.dataset.prefetched = String(this.queue.length);
      return item;
    }
    // No prefetch available: the server must first see the last grade or skip.
    if (waitFor) await waitFor.catch(() => undefined);
    this.exhausted = false;
    const item = await this.fetchOne();
    return item;
  }

  show(item, grade = null) {
    this.current = item ? { item, clientKey: newClientKey(), shownAt: performance.now(), grade } : null;
  }

  /** Post the current grade (not awaited by the caller) and remember it for undo. */
  submit() {
    const { item, clientKey, shownAt, grade } = this.current;
    const entry = { item, grade, label: null, promise: null };
    entry.promise = this.api
      .submitLabel({ trajectoryId: item.trajectory_id, grade, clientKey, timeTakenMs: performance.now() - shownAt })
      .then((label) => {
        entry.label = label;
        return label;
      })
      .catch((err) => {
        this.history = this.history.filter((h) => h !== entry);
        this.gradedThisSession -= 1;
        this.queue.unshift(item);
        this.onError(err, `Grade ${grade} for trajectory #${item.trajectory_id} was not saved; it is queued again`);
        throw err;
      });
    this.history.push(entry);
    this.gradedThisSession += 1;
    return entry.promise;
  }

  /** Skip the current item (POST /labels/skip); resolves when the server has it. */
  skip() {
    const { item } = this.current;
    return this.api.skip(item.trajectory_id);
  }

  /** Delete the last grade; resolves the entry (item + old grade) to show again, or null. */
  async undo() {
    const entry = this.history.pop();
    if (!entry) return null;
    let label;
    try {
      label = await entry.promise;
    } catch {
      return null; // it was never stored; its item is already queued again
    }
    try {
      await this.api.deleteLabel(label.id);
    } catch (err) {
      this.history.push(entry);
      throw err;
    }
    this.gradedThisSession -= 1;
    if (this.current) this.queue.unshift(this.current.item);
    return entry;
  }
}
