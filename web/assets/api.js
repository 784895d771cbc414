// HTTP client for /api/v1: bearer token from sessionStorage, readable error messages.

export const API = "/api/v1";
const TOKEN_KEY = "wardslam.token";

export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

let onUnauthorized = () => {};

export function setUnauthorizedHandler(handler) {
  onUnauthorized = handler;
}

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

function authHeaders() {
  const token = getToken();
  return token ? { Authorization: `Bearer ${token}` } : {};
}

/** Turn a FastAPI error body into one sentence: 422 lists name the field. */
export function describeError(status, body) {
  const detail = body && typeof body === "object" ? body.detail ?? body.message : body;
  if (Array.isArray(detail)) {
    return detail
      .map((item) => {
        const loc = (item.loc || []).filter((part) => part !== "body" && part !== "query");
        return loc.length ? `${loc.join(".")}: ${item.msg}` : item.msg;
      })
      .join("; ");
  }
  if (typeof detail === "string" && detail) return detail;
  if (detail && typeof detail === "object") return detail.message || JSON.stringify(detail);
  const reasons = {
    401: "Not signed in: an access token is required.",
    403: "This token is not allowed to do that.",
    404: "Not found.",
    413: "The upload is too large for this server.",
    500: "The server hit an internal error.",
    502: "The server is unreachable.",
    503: "The server is not ready yet.",
  };
  return reasons[status] || `Request failed (HTTP ${status}).`;
}

async function parseBody(response) {
  const type = response.headers.get("content-type") || "";
  if (type.includes("application/json")) return response.json();
  const text = await response.text();
  return text;
}

/** fetch() under /api/v1 with auth; resolves to parsed JSON, rejects with ApiError. */
export async function api(path, { method = "GET", json, form, raw = false, signal } = {}) {
  const headers = { ...authHeaders() };
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form !== undefined) {
    body = form;
  }
  let response;
  try {
    response = await fetch(path.startsWith("/") ? path : `${API}/${path}`, {
      method,
      headers,
      body,
      signal,
    });
  } catch (error) {
    if (error.name === "AbortError") throw error;
    throw new ApiError(0, "Cannot reach the server. Check the network connection.");
  }
  if (!response.ok) {
    const parsed = await parseBody(response).catch(() => null);
    if (response.status === 401) onUnauthorized();
    throw new ApiError(response.status, describeError(response.status, parsed));
  }
  if (raw) return response;
  if (response.status === 204) return null;
  return parseBody(response);
}

/** Fetch a file with auth and return an object URL (for images and downloads). */
export async function blobUrl(path) {
  const response = await api(path, { raw: true });
  return URL.createObjectURL(await response.blob());
}

/** Download a file with auth under the given file name. */
export async function download(path, fileName) {
  const url = await blobUrl(path);
  const link = document.createElement("a");
  link.href = url;
  link.download = fileName;
  document.body.appendChild(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 30000);
}

/** WebSocket URL for a path under /api/v1; the token travels as a query parameter. */
export function wsUrl(path) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const token = getToken();
  const query = token ? `?token=${encodeURIComponent(token)}` : "";
  return `${scheme}//${location.host}${API}/${path}${query}`;
}
