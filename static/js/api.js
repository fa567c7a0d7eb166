// The one way this app talks HTTP to the clinic API: same-origin cookie, the CSRF token on
// every state-changing request, JSON in and out, and every refusal turned into an
// ApiError whose message is the server's one line (or, for a 422, the list of fields).
// A 401 anywhere calls the handler main.js installs (back to the login page).

const UNSAFE = new Set(["POST", "PUT", "PATCH", "DELETE"]);

let csrfToken = null;
let unauthorizedHandler = () => {};

/** Time of the last answered request [ms since epoch]: the server's idle clock restarts then. */
export let lastRequestAt = 0;

export function setCsrfToken(token) {
  csrfToken = token || null;
}

export function onUnauthorized(handler) {
  unauthorizedHandler = handler;
}

export class ApiError extends Error {
  constructor(status, body, retryAfterS = null) {
    super(describe(status, body, retryAfterS));
    this.name = "ApiError";
    this.status = status;
    this.body = body;
    this.retryAfterS = retryAfterS;
  }

  /** FastAPI's 422 list: [{loc: ["body", "field", ...], msg}], or []. */
  get fieldErrors() {
    const detail = this.body && this.body.detail;
    return this.status === 422 && Array.isArray(detail) ? detail : [];
  }
}

function describe(status, body, retryAfterS) {
  const detail = body && typeof body === "object" ? body.detail : body;
  if (status === 0) return `The server cannot be reached (${detail}).`;
  if (status === 429) {
    return `Too many attempts: try again${retryAfterS ? ` in ${retryAfterS} s` : " in a minute"}.`;
  }
  if (Array.isArray(detail)) {
    return detail.map((d) => `${(d.loc || []).filter((p) => p !== "body").join(".")}: ${d.msg}`).join("; ");
  }
  if (typeof detail === "string" && detail) return detail;
  if (status === 403) return "Your role may not do this (observers read only).";
  if (status === 404) return "Not found.";
  return `The server answered HTTP ${status}.`;
}

/**
 * api("POST", "/api/patients", {body: {...}}) → parsed JSON (null for 204).
 * Options: body (JSON-encoded), query (object; null/"" values dropped), signal,
 * auth: false to not treat a 401 as "signed out" (the login form itself).
 */
export async function api(method, path, { body, query, signal, auth = true } = {}) {
  let url = path;
  if (query) {
    const params = new URLSearchParams();
    for (const [k, v] of Object.entries(query)) {
      if (v !== null && v !== undefined && v !== "") params.set(k, String(v));
    }
    const qs = params.toString();
    if (qs) url += `?${qs}`;
  }
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (UNSAFE.has(method) && csrfToken) headers["X-CSRF-Token"] = csrfToken;
  let response;
  try {
    response = await fetch(url, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      credentials: "same-origin",
      signal,
    });
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError(0, err.message || "network error");
  }
  lastRequestAt = Date.now();
  const type = response.headers.get("content-type") || "";
  let data = null;
  if (response.status !== 204) {
    data = type.includes("json") ? await response.json().catch(() => null) : await response.text();
  }
  if (!response.ok) {
    const retry = Number(response.headers.get("retry-after")) || null;
    const error = new ApiError(response.status, data, retry);
    if (response.status === 401 && auth) unauthorizedHandler(error);
    throw error;
  }
  return data;
}

export const get = (path, query, opts = {}) => api("GET", path, { ...opts, query });
export const post = (path, body, opts = {}) => api("POST", path, { ...opts, body });
export const patch = (path, body, opts = {}) => api("PATCH", path, { ...opts, body });
export const put = (path, body, opts = {}) => api("PUT", path, { ...opts, body });
export const del = (path, opts = {}) => api("DELETE", path, opts);
