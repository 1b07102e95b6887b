// Users page (admin): list users and create one; the new token is shown once.

import { el, showError, startPage } from "./shell.js";

const $ = (id) => document.getElementById(id);
const started = startPage({ role: "admin" });

async function refresh(api) {
  const users = await api.listUsers();
  $("users-body").replaceChildren(...users.map((u) => el("tr", { "data-user-id": u.id },
    el("td", { class: "num", text: u.id }), el("td", { text: u.name }), el("td", { text: u.role }))));
}

async function create(api, event) {
  event.preventDefault();
  try {
    const user = await api.createUser({ name: $("u-name").value.trim(), role: $("u-role").value });
    $("new-token").hidden = false;
    $("new-token-name").textContent = `${user.name} (${user.role})`;
    $("new-token-value").textContent = user.token;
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
