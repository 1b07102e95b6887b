// The grading rubric (GET /rubric): anchor examples of grades 0, 3, 5, 7, 10 for boost and
// EGR.  Shown open in the grading panel on a calibrator's first visit (remembered in
// localStorage), always under "?" in the help dialog, and editable there by an admin (PUT).

import { el } from "./shell.js";

const OUTPUTS = [["boost", "Boost pressure"], ["egr", "EGR rate"]];
const GRADES = ["0", "3", "5", "7", "10"];

function rubricView(rubric, { editable = false } = {}) {
  const blocks = OUTPUTS.map(([key, title]) => el("section", { class: "rubric-output", "data-output": key },
    el("h3", { text: title }),
    el("dl", {}, GRADES.flatMap((g) => [
      el("dt", { text: g }),
      el("dd", {}, editable
        ? el("textarea", { "data-grade": g, "aria-label": `${title}, grade ${g}` }, rubric[key][g] ?? "")
        : rubric[key][g] ?? "—"),
    ]))));
  const overall = editable
    ? el("textarea", { "data-overall": "true", "aria-label": "How the outputs combine" }, rubric.overall)
    : el("p", { text: rubric.overall });
  return [...blocks, el("h3", { text: "Both outputs" }), overall];
}

function readEdited(root) {
  const out = { overall: root.querySelector("[data-overall]").value };
  for (const [key] of OUTPUTS) {
    out[key] = Object.fromEntries(GRADES.map((g) =>
      [g, root.querySelector(`[data-output='${key}'] [data-grade='${g}']`).value]));
  }
  return out;
}

/** Fill the first-use card and the help dialog; wire the admin's edit / save. */
export async function showRubric(api, me) {
  let rubric = await api.getRubric();
  const card = document.getElementById("rubric-card");
  const body = document.getElementById("rubric-body");
  const help = document.getElementById("help-rubric");
  const seenKey = `mpctune.rubricSeen.${me.id}`;
  const draw = () => {
    body.replaceChildren(...rubricView(rubric));
    help.replaceChildren(...rubricView(rubric));
    if (rubric.updated_by) help.append(el("p", { class: "hint", text: `Last edited by ${rubric.updated_by}.` }));
  };
  draw();
  card.hidden = false;
  card.open = !window.localStorage.getItem(seenKey); // open on first use only
  window.localStorage.setItem(seenKey, "1");
  document.body.dataset.rubric = card.open ? "first-use" : "seen";
  if (me.role !== "admin") return;
  const edit = el("button", { type: "button", id: "rubric-edit", text: "Edit rubric" });
  const status = el("p", { class: "status", role: "status" });
  edit.addEventListener("click", async () => {
    if (edit.dataset.editing !== "true") {
      help.replaceChildren(...rubricView(rubric, { editable: true }));
      help.classList.add("rubric-edit");
      edit.dataset.editing = "true";
      edit.textContent = "Save rubric";
      return;
    }
    try {
      rubric = await api.putRubric(readEdited(help));
      help.classList.remove("rubric-edit");
      edit.dataset.editing = "false";
      edit.textContent = "Edit rubric";
      draw();
      status.textContent = "Rubric saved.";
    } catch (err) {
      status.textContent = `Not saved: ${err.detail ?? err}`;
    }
  });
  help.after(edit, status);
}
