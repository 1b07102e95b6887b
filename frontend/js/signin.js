// Sign-in: check the token with GET /me, keep token and identity in sessionStorage, then go
// to the page asked for (?next=) when the role allows it, else the role's home page.

import { ApiClient, roleAtLeast } from "./api.js";
import { PAGES, homeFor, saveSession, showError, storedSession } from "./shell.js";

function destination(role) {
  const next = new URLSearchParams(window.location.search).get("next");
  const page = PAGES.find((p) => p.href === next);
  return page && roleAtLeast(role, page.role) ? page.href : homeFor(role);
}

async function signIn(event) {
  event.preventDefault();
  const token = document.getElementById("token").value.trim();
  const status = document.getElementById("signin-status");
  const button = document.getElementById("signin-button");
  button.disabled = true;
  status.textContent = "Checking token…";
  try {
    const me = await new ApiClient({ token }).me();
    saveSession(token, me);
    status.textContent = `Signed in as ${me.name} (${me.role}).`;
    window.location.assign(destination(me.role));
  } catch (err) {
    status.textContent = "Sign-in failed.";
    showError(err, "Sign in");
  } finally {
    button.disabled = false;
  }
}

const existing = storedSession();
if (existing) {
  document.getElementById("signin-status").textContent =
    `Already signed in as ${existing.me.name} (${existing.me.role}); signing in again replaces it.`;
}
document.getElementById("signin-form").addEventListener("submit", signIn);
