// Users page (admin): list users, create one (the new token is shown once), change a
// user's role, disable or re-enable them, rotate or revoke their token. Each change takes
// effect at once on the server.

import { el, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "admin" });
const ROLES = ["calibrator", "engineer", "admin"];

function showToken(user, why) {
  $("new-token").hidden = false;
  $("new-token-name").textContent = `${user.name} (${user.role}, ${why})`;
  $("new-token-value").textContent = user.token;
}

async function act(api, what, run) {
  try {
    $("user-status").textContent = await run();
    await refresh(api);
  } catch (err) {
    showError(err, what);
    await refresh(api);
  }
}

function roleSelect(api, u) {
  const select = el("select", { "aria-label": `role of ${u.name}`, "data-action": "role" },
    ...ROLES.map((r) => el("option", { value: r, selected: r === u.role, text: r })));
  select.addEventListener("change", () => act(api, "Change role", async () => {
    const changed = await api.updateUser(u.id, { role: select.value });
    return `${changed.name} is now ${changed.role}`;
  }));
  return select;
}

function row(api, u) {
  const access = el("button", {
    type: "button", "data-action": u.disabled ? "enable" : "disable",
    text: u.disabled ? "Enable" : "Disable",
    onclick: () => act(api, "Change access", async () => {
      const changed = await api.updateUser(u.id, { disabled: !u.disabled });
      return `${changed.name} ${changed.disabled ? "disabled" : "enabled"}`;
    }),
  });
  const rotate = el("button", {
    type: "button", "data-action": "rotate", text: "New token",
    onclick: () => act(api, "Rotate token", async () => {
      showToken(await api.rotateToken(u.id), "new token; the old one no longer works");
      return `new token issued for ${u.name}`;
    }),
  });
  const revoke = el("button", {
    type: "button", "data-action": "revoke", text: "Revoke",
    onclick: () => act(api, "Revoke token", async () => {
      await api.revokeToken(u.id);
      return `token of ${u.name} revoked`;
    }),
  });
  return el("tr", { "data-user-id": u.id, class: u.disabled ? "disabled" : null },
    el("td", { class: "num", text: u.id }), el("td", { text: u.name }),
    el("td", {}, roleSelect(api, u)),
    el("td", {}, el("span", { text: u.disabled ? "disabled " : "enabled " }), access),
    el("td", {}, rotate, " ", revoke));
}

async function refresh(api) {
  const users = await api.listUsers();
  $("users-body").replaceChildren(...users.map((u) => row(api, u)));
}

async function create(api, event) {
  event.preventDefault();
  try {
    const user = await api.createUser({ name: $("u-name").value.trim(), role: $("u-role").value });
    showToken(user, "shown only once");
    $("u-name").value = "";
    await refresh(api);
  } catch (err) {
    showError(err, "Create user");
  }
}

async function main({ api }) {
  $("user-form").addEventListener("submit", (event) => create(api, event));
  await refresh(api);
  document.body.dataset.ready = "true";
}

if (started) main(started).catch((err) => showError(err, "Users page"));
