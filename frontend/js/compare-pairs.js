// Where the Compare page's pairs come from and where its choices go.
//
// Pairs: the trajectories of the last RECENT pairs are excluded (GET /labelling/pair takes
// `exclude`), a pair already compared in this tab is asked again instead of shown (both kept
// in sessionStorage), and the trajectory that sat on side A less often is put there, so one
// trajectory does not stay on side A.  Choices: POST /comparisons run in the background one at
// a time from an outbox (sessionStorage); a failed post stays queued and is retried with its
// client_key (idempotent); a 401 stops sending and offers a sign-in in place.

import { offerSignIn, showError } from "./shell.js";

const RECENT = 6; // pairs whose trajectories are not served again right away
const ASK_AGAIN = 3; // fresh asks when the server returns a pair already compared

const pairKey = (a, b) => (a < b ? `${a}-${b}` : `${b}-${a}`);

export function comparePairs(api, me, { onError = showError } = {}) {
  const storeKey = `mpctune.compare.${me.id}`;
  const saved = JSON.parse(sessionStorage.getItem(storeKey) ?? "{}");
  const state = {
    seen: new Set(saved.seen ?? []), // pair keys compared in this tab
    recent: saved.recent ?? [], // [[a, b], ...] last shown pairs
    sideA: saved.sideA ?? {}, // trajectory id → times shown on side A
    outbox: saved.outbox ?? [],
  };
  let sending = null;
  const self = { expired: false };

  const persist = () => sessionStorage.setItem(storeKey, JSON.stringify({
    seen: [...state.seen].slice(-500), recent: state.recent, sideA: state.sideA, outbox: state.outbox,
  }));

  /** Put on side A the trajectory that was there less often (ties: keep the server's order). */
  function arrange(pair) {
    const [na, nb] = [state.sideA[pair.a.trajectory_id] ?? 0, state.sideA[pair.b.trajectory_id] ?? 0];
    const out = nb < na ? { ...pair, a: pair.b, b: pair.a } : pair;
    state.sideA[out.a.trajectory_id] = (state.sideA[out.a.trajectory_id] ?? 0) + 1;
    state.recent = [...state.recent, [out.a.trajectory_id, out.b.trajectory_id]].slice(-RECENT);
    persist();
    return out;
  }

  /** A pair not compared yet in this tab, avoiding recent trajectories when possible. */
  self.fetch = async () => {
    const recentIds = state.recent.flat();
    let exclude = [...new Set(recentIds)];
    for (let attempt = 0; attempt <= ASK_AGAIN; attempt += 1) {
      let pair = await api.pair({ exclude });
      if (!pair && exclude.length > 2) {
        exclude = state.recent.length ? state.recent[state.recent.length - 1] : []; // small pool
        pair = await api.pair({ exclude });
      }
      if (!pair) return null;
      const key = pairKey(pair.a.trajectory_id, pair.b.trajectory_id);
      if (!state.seen.has(key)) return arrange(pair);
      exclude = [...new Set([...exclude, pair.a.trajectory_id])]; // ask for another one
    }
    return null;
  };

  function expire(err) {
    if (self.expired) return;
    self.expired = true;
    document.body.dataset.expired = "true";
    offerSignIn({
      me,
      detail: () => `${state.outbox.length} choice(s) waiting to be sent. ${err?.detail ?? ""}`.trim(),
      onSignedIn: async (token) => {
        api.token = token;
        self.expired = false;
        delete document.body.dataset.expired;
        await self.flush();
      },
    });
  }

  self.report = (err, what) => {
    if (err && err.status === 401) expire(err);
    else onError(err, what);
  };

  /** Send the outbox in order; resolves when it is empty or sending has to stop. */
  self.flush = () => {
    if (sending) return sending;
    sending = (async () => {
      while (state.outbox.length && !self.expired) {
        const body = state.outbox[0];
        try {
          await api.submitComparison(body);
        } catch (err) {
          self.report(err, `Comparison #${body.aId} vs #${body.bId} not saved yet (kept, retried with the next choice)`);
          break;
        }
        state.outbox.shift();
        persist();
      }
      document.body.dataset.outbox = String(state.outbox.length);
    })().finally(() => {
      sending = null;
    });
    return sending;
  };

  /** Queue one choice and send it in the background (not awaited by the page). */
  self.post = (body) => {
    state.outbox.push(body);
    state.seen.add(pairKey(body.aId, body.bId));
    persist();
    document.body.dataset.outbox = String(state.outbox.length);
    self.flush();
  };

  if (state.outbox.length) self.flush();
  return self;
}
