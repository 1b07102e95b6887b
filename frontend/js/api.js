// The one REST client of the browser app.  It mirrors docs/api.md (`/api/v1`): one method per
// route, arguments and results named as in the schemas.  Every failure becomes an ApiError
// carrying the HTTP status, the server's short error code and its readable detail, so pages
// can show it in full; nothing is swallowed here.

// Job kinds and their params are not repeated here: the Jobs page builds its form from
// GET /job-kinds (the server's own schemas, defaults and bounds).

export const ROLES = Object.freeze(["calibrator", "engineer", "admin"]);

/** True when `role` can do what `required` can (calibrator < engineer < admin). */
export function roleAtLeast(role, required) {
  return ROLES.indexOf(role) >= ROLES.indexOf(required) && ROLES.includes(role);
}

/** An error answered by the API (or a network failure, status 0). */
export class ApiError extends Error {
  constructor(status, code, detail, { method = "", path = "" } = {}) {
    super(`${method} ${path} → ${status || "network"} ${code}: ${detail}`.trim());
    this.name = "ApiError";
    this.status = status;
    this.code = code;
    this.detail = detail;
    this.method = method;
    this.path = path;
  }
}

/** Turn the `detail` of an error body (string, list of field errors, object) into text. */
export function describeDetail(detail) {
  if (detail == null) return "";
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail
      .map((d) => {
        if (d && typeof d === "object" && "msg" in d) {
          const loc = Array.isArray(d.loc) ? d.loc.join(".") : d.loc ?? d.field ?? "";
          return loc ? `${loc}: ${d.msg}` : d.msg;
        }
        if (d && typeof d === "object" && "field" in d) return `${d.field}: ${d.message ?? d.reason ?? ""}`;
        return typeof d === "string" ? d : JSON.stringify(d);
      })
      .join("; ");
  }
  return JSON.stringify(detail);
}

function queryString(query) {
  const params = new URLSearchParams();
  for (const [key, value] of Object.entries(query ?? {})) {
    if (value === undefined || value === null || value === "") continue;
    if (Array.isArray(value) && value.length === 0) continue;
    params.set(key, Array.isArray(value) ? value.join(",") : String(value));
  }
  const text = params.toString();
  return text ? `?${text}` : "";
}

export class ApiClient {
  /**
   * @param {{token?: string|null, baseUrl?: string, fetchImpl?: typeof fetch}} options
   */
  constructor({ token = null, baseUrl = "/api/v1", fetchImpl = null } = {}) {
    this.token = token;
    this.baseUrl = baseUrl;
    this.fetchImpl = fetchImpl ?? window.fetch.bind(window);
  }

  /** Send one request; resolve the parsed JSON body, a Blob/text when asked, or null (204). */
  async request(method, path, { query, body, as = "json" } = {}) {
    const url = `${this.baseUrl}${path}${queryString(query)}`;
    const headers = { Accept: as === "json" ? "application/json" : "*/*" };
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    const init = { method, headers };
    if (body !== undefined) {
      headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(body);
    }
    let response;
    try {
      response = await this.fetchImpl(url, init);
    } catch (err) {
      throw new ApiError(0, "network_error", `server unreachable (${err.message})`, { method, path });
    }
    if (!response.ok) throw await this.#errorFrom(response, method, path);
    if (response.status === 204) return null;
    if (as === "blob") return response.blob();
    if (as === "text") return response.text();
    const text = await response.text();
    return text ? JSON.parse(text) : null;
  }

  async #errorFrom(response, method, path) {
    let code = `http_${response.status}`;
    let detail = response.statusText || "request failed";
    const text = await response.text().catch(() => "");
    try {
      const parsed = JSON.parse(text);
      code = parsed.error ?? code;
      detail = describeDetail(parsed.detail ?? parsed.message ?? parsed) || detail;
      // 422 bodies list each invalid field and why.
      for (const f of Array.isArray(parsed.fields) ? parsed.fields : []) {
        const line = String(f.message ?? "").startsWith(f.field) ? f.message : describeDetail([f]);
        if (!detail.includes(line)) detail += `\n${line}`;
      }
    } catch {
      if (text) detail = text.slice(0, 2000);
    }
    return new ApiError(response.status, code, detail, { method, path });
  }

  // Identity
  me() { return this.request("GET", "/me"); }
  listUsers() { return this.request("GET", "/users"); }
  createUser({ name, role }) { return this.request("POST", "/users", { body: { name, role } }); }
  updateUser(id, { role, disabled } = {}) {
    const body = {};
    if (role !== undefined) body.role = role;
    if (disabled !== undefined) body.disabled = disabled;
    return this.request("PATCH", `/users/${id}`, { body });
  }
  rotateToken(id) { return this.request("POST", `/users/${id}/token`); }
  revokeToken(id) { return this.request("DELETE", `/users/${id}/token`); }
  health() { return this.request("GET", "/health"); }

  // Labelling.  `exclude` lists trajectory ids already on screen or prefetched, so the server
  // can hand out a different item (ignored by servers that do not know the parameter).
  nextItem({ region = null, exclude = [], session = null } = {}) {
    return this.request("GET", "/labelling/next", { query: { region, exclude, session } });
  }
  pair({ region = null, exclude = [] } = {}) {
    return this.request("GET", "/labelling/pair", { query: { region, exclude } });
  }
  submitLabel({ trajectoryId, grade, clientKey, timeTakenMs = null }) {
    const body = { trajectory_id: trajectoryId, grade, client_key: clientKey };
    if (timeTakenMs !== null) body.time_taken_ms = Math.round(timeTakenMs);
    return this.request("POST", "/labels", { body });
  }
  deleteLabel(labelId) { return this.request("DELETE", `/labels/${labelId}`); }
  trajectoryItem(trajectoryId) { return this.request("GET", `/labelling/trajectories/${trajectoryId}`); }
  getRubric() { return this.request("GET", "/rubric"); }
  putRubric(rubric) { return this.request("PUT", "/rubric", { body: rubric }); }
  skip(trajectoryId) { return this.request("POST", "/labels/skip", { body: { trajectory_id: trajectoryId } }); }
  submitComparison({ aId, bId, outcome, clientKey, verdicts = null }) {
    const body = { a_id: aId, b_id: bId, outcome, client_key: clientKey };
    if (verdicts) body.verdicts = verdicts; // {boost, egr}: per-output "a" | "b" | "tie"
    return this.request("POST", "/comparisons", { body });
  }
  listLabels({ format = "json", userId = null, kind = null } = {}) {
    return this.request("GET", "/labels", { query: { format, user_id: userId, kind }, as: format === "csv" ? "text" : "json" });
  }

  // Jobs
  submitJob(kind, params) { return this.request("POST", "/jobs", { body: { kind, params } }); }
  listJobs({ status = null, kind = null } = {}) { return this.request("GET", "/jobs", { query: { status, kind } }); }
  getJob(id) { return this.request("GET", `/jobs/${id}`); }
  cancelJob(id) { return this.request("POST", `/jobs/${id}/cancel`); }
  listWorkers() { return this.request("GET", "/workers"); }

  // Cost models
  listCostModels() { return this.request("GET", "/cost-models"); }
  getCostModel(id) { return this.request("GET", `/cost-models/${id}`); }

  // Controllers
  listControllers() { return this.request("GET", "/controllers"); }
  getController(id) { return this.request("GET", `/controllers/${id}`); }
  controllerDcm(id) { return this.request("GET", `/controllers/${id}.dcm`, { as: "text" }); }
  controllerMat(id) { return this.request("GET", `/controllers/${id}.mat`, { as: "blob" }); }
  controllerResponses(id, region) { return this.request("GET", `/controllers/${id}/responses`, { query: { region } }); }
  controllerCycle(id, plant = null) { return this.request("GET", `/controllers/${id}/cycle`, { query: { plant } }); }
  controllerPlantResponses(id, plant, region = null) {
    return this.request("GET", `/controllers/${id}/responses`, { query: { plant, region } });
  }
  listValidations(id) { return this.request("GET", `/controllers/${id}/validations`); }
  getValidation(id, validationId, { includeSeries = false } = {}) {
    return this.request("GET", `/controllers/${id}/validations/${validationId}`, { query: { include_series: includeSeries || null } });
  }

  // Plants
  listPlants() { return this.request("GET", "/plants"); }
}
