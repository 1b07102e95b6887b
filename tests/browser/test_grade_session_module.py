"""GradingSession (frontend/js/grade-session.js) under Node with a fake API and storage.

What a reload or an expired token must not lose: the chosen grade of the item on screen,
the undo history and the grades not yet stored (sent later with their own client keys).
"""

from __future__ import annotations

import pytest
from test_frontend_modules import NODE, run_module

pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")

PRELUDE = """
  globalThis.window = { crypto: globalThis.crypto };
  const { GradingSession } = await import("./grade-session.js");
  class MemoryStorage {
    constructor() { this.data = {}; }
    getItem(k) { return k in this.data ? this.data[k] : null; }
    setItem(k, v) { this.data[k] = String(v); }
  }
  const item = (id) => ({ trajectory_id: id, region: 0, progress: {} });
  function fakeApi() {
    const api = { expired: false, posted: [], deleted: [], nextId: 1 };
    api.submitLabel = async (body) => {
      if (api.expired) {
        const e = new Error("401"); e.status = 401; e.detail = "expired"; throw e;
      }
      api.posted.push(body);
      return { id: 100 + api.posted.length, grade: body.grade };
    };
    api.deleteLabel = async (id) => { api.deleted.push(id); return null; };
    api.trajectoryItem = async (id) => item(id);
    api.nextItem = async () => item(api.nextId++);
    return api;
  }
  const hooks = (log) => ({ onError: (e, w) => log.push(["error", w]), onProgress: () => {},
    onExpired: () => log.push(["expired"]) });
"""


def test_expired_grades_wait_in_the_outbox_and_resume_with_their_keys() -> None:
    script = (
        PRELUDE
        + """
      const api = fakeApi(); const log = []; const storage = new MemoryStorage();
      const s = new GradingSession(api, hooks(log), { storageKey: "k", storage });
      s.show(item(1)); s.setGrade(7); await s.submit();
      api.expired = true;
      s.show(item(2)); s.setGrade(4); await s.submit();
      const key2 = s.history[1].clientKey;
      // A reload: a new session on the same storage.
      const t = new GradingSession(api, hooks(log), { storageKey: "k", storage });
      await t.restore(); t.show(item(3)); t.setGrade(9);
      const u = new GradingSession(api, hooks(log), { storageKey: "k", storage });
      const restored = await u.restore();
      api.expired = false;
      const sent = await u.resume();
      console.log(JSON.stringify({ log, restored, current: u.current.item.trajectory_id,
        grade: u.current.grade, sent, posted: api.posted.map((p) => [p.trajectoryId, p.grade]),
        sameKey: api.posted[1].clientKey === key2, history: u.history.length,
        outbox: u.outbox.length }));
    """
    )
    out = run_module(script)
    assert out["log"] == [["expired"]]
    assert out["restored"] is True and out["current"] == 3 and out["grade"] == 9
    assert out["sent"] == 1 and out["posted"] == [[1, 7], [2, 4]] and out["sameKey"]
    assert out["history"] == 2 and out["outbox"] == 0


def test_undo_after_reload_deletes_the_stored_label_and_drops_unsent_ones() -> None:
    script = (
        PRELUDE
        + """
      const api = fakeApi(); const log = []; const storage = new MemoryStorage();
      const s = new GradingSession(api, hooks(log), { storageKey: "k", storage });
      s.show(item(1)); s.setGrade(6); await s.submit();
      api.expired = true;
      s.show(item(2)); s.setGrade(3); await s.submit();
      s.show(item(3));
      const r = new GradingSession(api, hooks(log), { storageKey: "k", storage });
      await r.restore();
      const first = await r.undo();   // the unsent grade: leaves the outbox, no DELETE
      const second = await r.undo();  // the stored one: DELETE /labels/101
      const third = await r.undo();   // nothing left
      await r.settled();
      console.log(JSON.stringify({ first: [first.item.trajectory_id, first.grade],
        second: [second.item.trajectory_id, second.grade], third, deleted: api.deleted,
        outbox: r.outbox.length, queue: r.queue.map((q) => q.trajectory_id) }));
    """
    )
    out = run_module(script)
    assert out["first"] == [2, 3] and out["second"] == [1, 6] and out["third"] is None
    assert out["deleted"] == [101] and out["outbox"] == 0
    assert out["queue"] == [3, 3]  # the item on screen goes back in front after each undo
