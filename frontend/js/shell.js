// What every page shares: the signed-in session (token and identity in sessionStorage), the
// role-based navigation, and the error area where every API error is shown in full.

import { ApiClient, ApiError, roleAtLeast } from "./api.js";

const TOKEN_KEY = "mpctune.token";
const ME_KEY = "mpctune.me";

/** Pages of the app, in nav order, with the least role that sees them. */
export const PAGES = Object.freeze([
  { href: "grade.html", title: "Grade", role: "calibrator" },
  { href: "compare.html", title: "Compare", role: "calibrator" },
  { href: "labels.html", title: "My labels", role: "calibrator" },
  { href: "jobs.html", title: "Jobs", role: "engineer" },
  { href: "campaigns.html", title: "Campaigns", role: "engineer" },
  { href: "bench.html", title: "Bench", role: "engineer" },
  { href: "models.html", title: "Models", role: "engineer" },
  { href: "controllers.html", title: "Controllers", role: "engineer" },
  { href: "users.html", title: "Users", role: "admin" },
]);

export function storedSession() {
  const token = sessionStorage.getItem(TOKEN_KEY);
  const me = sessionStorage.getItem(ME_KEY);
  return token && me ? { token, me: JSON.parse(me) } : null;
}

export function saveSession(token, me) {
  sessionStorage.setItem(TOKEN_KEY, token);
  sessionStorage.setItem(ME_KEY, JSON.stringify(me));
}

export function signOut() {
  sessionStorage.removeItem(TOKEN_KEY);
  sessionStorage.removeItem(ME_KEY);
  window.location.assign("index.html");
}

/** The first page this role may open (where sign-in lands). */
export function homeFor(role) {
  return role === "calibrator" ? "grade.html" : "jobs.html";
}

function currentPage() {
  return window.location.pathname.split("/").pop() || "index.html";
}

/**
 * Show an error in the page's alert area, with everything the server said.  Returns the
 * element so callers can remove it once the condition is fixed.
 */
export function showError(err, context = "") {
  const area = document.getElementById("errors");
  const box = document.createElement("div");
  const repeat = [...(area?.querySelectorAll(".error[data-key]") ?? [])].find((b) => b.dataset.key === errorKey(err, context));
  if (repeat) {
    // The same error again (e.g. every retry of one request): count it, do not stack boxes.
    repeat.dataset.count = String(Number(repeat.dataset.count ?? "1") + 1);
    repeat.querySelector(".count").textContent = ` (×${repeat.dataset.count})`;
    return repeat;
  }
  box.dataset.key = errorKey(err, context);
  box.className = "error";
  box.setAttribute("role", "alert");
  const head = document.createElement("strong");
  const body = document.createElement("pre");
  if (err instanceof ApiError) {
    head.textContent = `${context ? context + ": " : ""}${err.status ? "HTTP " + err.status : "Network"} · ${err.code}`;
    body.textContent = `${err.detail}\n(${err.method} ${err.path})`;
  } else {
    head.textContent = `${context ? context + ": " : ""}Error`;
    // A stack trace only for what nobody expected; a refusal (e.g. a role) is a sentence.
    const unexpected = context === "Unexpected" || !(err instanceof Error) || err.name !== "Error";
    body.textContent = err instanceof Error ? (unexpected && err.stack ? err.stack : err.message) : String(err);
  }
  const close = document.createElement("button");
  close.type = "button";
  close.className = "dismiss";
  close.textContent = "Dismiss";
  close.addEventListener("click", () => box.remove());
  const count = document.createElement("span");
  count.className = "count";
  box.append(head, count, close, body);
  (area ?? document.body).prepend(box);
  if (err instanceof ApiError && err.status === 401 && currentPage() !== "index.html") {
    const link = document.createElement("a");
    link.href = `index.html?next=${encodeURIComponent(currentPage())}`;
    link.textContent = "Sign in again";
    box.append(link);
  }
  return box;
}

function errorKey(err, context) {
  return err instanceof ApiError ? `${context}|${err.status}|${err.code}|${err.detail}` : `${context}|${String(err)}`;
}

/**
 * One "session expired" box with a token prompt, in place of the page's work (nothing is
 * reloaded, so what the page holds is kept).  `onSignedIn(token)` runs once a token of the
 * same user is accepted by GET /me; the box stays (with the reason) if it throws.
 * @param {{me: {id: number, name: string}, detail: () => string, onSignedIn: (token: string) => Promise<void>}} options
 */
export function offerSignIn({ me, detail, onSignedIn }) {
  const area = document.getElementById("errors") ?? document.body;
  let box = document.getElementById("session-expired");
  if (!box) {
    box = el("div", { class: "error session-expired", id: "session-expired", role: "alert" },
      el("strong", { text: "Session expired (HTTP 401)" }),
      el("p", { class: "why" }),
      el("form", { id: "resignin-form" },
        el("label", { for: "resignin-token", text: `API token of ${me.name}` }),
        el("input", { type: "password", id: "resignin-token", required: true, autocomplete: "off" }),
        el("button", { type: "submit", class: "primary", text: "Sign in again" })),
      el("p", { class: "status", role: "status" }));
    area.prepend(box);
  }
  box.querySelector(".why").textContent = `Your token is no longer accepted. ${detail()}`;
  const form = box.querySelector("form");
  form.onsubmit = async (event) => {
    event.preventDefault();
    const status = box.querySelector(".status");
    const token = box.querySelector("input").value.trim();
    try {
      const who = await new ApiClient({ token }).me();
      if (who.id !== me.id) {
        status.textContent = `That token belongs to ${who.name}; sign in as ${me.name} to keep these grades.`;
        return;
      }
      saveSession(token, who);
      await onSignedIn(token);
      box.remove();
    } catch (err) {
      status.textContent = err instanceof ApiError ? `Not accepted: HTTP ${err.status} ${err.code}: ${err.detail}` : String(err);
    }
  };
  return box;
}

function renderNav(me) {
  const nav = document.getElementById("nav");
  if (!nav) return;
  nav.replaceChildren();
  const list = document.createElement("ul");
  for (const page of PAGES) {
    if (!roleAtLeast(me.role, page.role)) continue;
    const item = document.createElement("li");
    const link = document.createElement("a");
    link.href = page.href;
    link.textContent = page.title;
    if (page.href === currentPage()) link.setAttribute("aria-current", "page");
    item.append(link);
    list.append(item);
  }
  const who = document.createElement("span");
  who.className = "who";
  who.textContent = `${me.name} (${me.role})`;
  who.dataset.role = me.role;
  const out = document.createElement("button");
  out.type = "button";
  out.textContent = "Sign out";
  out.addEventListener("click", signOut);
  nav.append(list, who, out);
}

/**
 * Cards scroll sideways when their table is wider than they are; a region that scrolls must
 * be reachable from the keyboard, so each such card gets tabindex=0 (and loses it again when
 * it fits).  Re-checked after every DOM change and resize, once per frame.
 */
function keepScrollersFocusable() {
  let queued = false;
  const check = () => {
    queued = false;
    for (const card of document.querySelectorAll(".card, .table-scroll")) {
      const scrolls = card.scrollWidth > card.clientWidth + 1;
      if (scrolls && !card.hasAttribute("tabindex")) {
        card.setAttribute("tabindex", "0");
        card.dataset.scrollFocus = "true";
      } else if (!scrolls && card.dataset.scrollFocus === "true") {
        card.removeAttribute("tabindex");
        delete card.dataset.scrollFocus;
      }
    }
  };
  const queue = () => {
    if (!queued) {
      queued = true;
      requestAnimationFrame(check);
    }
  };
  new MutationObserver(queue).observe(document.body, { childList: true, subtree: true });
  window.addEventListener("resize", queue);
  queue();
}

/**
 * Start a page: require a session whose role allows `role`, draw the nav, route uncaught
 * promise rejections to the error area.  Resolves {api, me}; redirects to sign-in otherwise.
 */
export function startPage({ role = "calibrator" } = {}) {
  window.addEventListener("unhandledrejection", (event) => showError(event.reason, "Unexpected"));
  window.addEventListener("error", (event) => showError(event.error ?? event.message, "Unexpected"));
  const session = storedSession();
  if (!session) {
    window.location.replace(`index.html?next=${encodeURIComponent(currentPage())}`);
    return null;
  }
  renderNav(session.me);
  keepScrollersFocusable();
  if (!roleAtLeast(session.me.role, role)) {
    showError(new Error(`This page needs the ${role} role; you are signed in as ${session.me.role}.`), "Not allowed");
    return null;
  }
  return { api: new ApiClient({ token: session.token }), me: session.me };
}

/** A random idempotency key for POST /labels and /comparisons (1..64 chars). */
export function newClientKey() {
  if (window.crypto && typeof window.crypto.randomUUID === "function") return window.crypto.randomUUID();
  const bytes = new Uint8Array(16);
  window.crypto.getRandomValues(bytes);
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

/** Create an element with attributes and children in one call. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** Save a Blob (or text) to disk under `filename` through a temporary object URL. */
export function download(blob, filename) {
  const url = URL.createObjectURL(blob);
  const link = el("a", { href: url, download: filename, hidden: true });
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

/** Format a number for tables: fixed significant digits, "—" for missing. */
export function fmt(value, digits = 3) {
  if (value === null || value === undefined || Number.isNaN(value)) return "—";
  if (typeof value !== "number") return String(value);
  if (value !== 0 && (Math.abs(value) >= 1e4 || Math.abs(value) < 1e-3)) return value.toExponential(digits - 1);
  return Number(value.toPrecision(digits)).toString();
}

/** Fill a <dl> with the entries of `object` (keys humanised, numbers formatted). */
export function fillKv(target, object) {
  target.replaceChildren();
  for (const [key, value] of Object.entries(object ?? {})) {
    const text = describeValue(value);
    target.append(el("dt", { text: key.replaceAll("_", " ") }), el("dd", { text }));
  }
  if (!target.children.length) target.append(el("dt", { text: "—" }), el("dd", { text: "none recorded" }));
}

/** Short text for a value of any JSON type: long lists are counted, objects listed flat. */
export function describeValue(value, nested = false) {
  if (value === null || value === undefined) return "—";
  if (Array.isArray(value)) {
    if (value.length > 6) return `${value.length} values`;
    const items = value.map((v) => describeValue(v, true)).join(", ");
    return nested ? `[${items}]` : items;
  }
  if (typeof value === "object") {
    const entries = Object.entries(value);
    if (!entries.length) return "—";
    if (nested) return `{${entries.map(([k, v]) => `${k}: ${describeValue(v, true)}`).join(", ")}}`;
    return entries.map(([k, v]) => `${k}=${describeValue(v, true)}`).join(", ");
  }
  return fmt(value, 4);
}
