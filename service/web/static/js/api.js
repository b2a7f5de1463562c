/* The /v1 API: the token only in the Authorization header; errors with their field messages. */
const TOKEN_KEY = "lowobs.token";
/** How often a job (a plan, an upload) is read again while it runs. */
export const POLL_MS = 300;

export const sleep = (ms) => new Promise((resolve) => { setTimeout(resolve, ms); });

export class ApiError extends Error {
  constructor(status, message, fields) {
    super(message);
    this.status = status;
    this.fields = fields; // {"vehicle.speed_max_km_s": "message", ...}
  }
}

let asking = null; // one dialog however many calls need the token at once

function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

async function askToken() {
  const dialog = document.getElementById("token-dialog");
  const input = document.getElementById("token-input");
  input.value = "";
  dialog.showModal();
  await new Promise((resolve) => dialog.addEventListener("close", resolve, { once: true }));
  sessionStorage.setItem(TOKEN_KEY, input.value.trim());
}

function errorOf(status, body) {
  const detail = body && body.detail;
  if (Array.isArray(detail)) {
    // FastAPI's 422: [{loc: ["body", "vehicle", "speed_max_km_s"], msg}]
    const fields = {};
    const lines = detail.map((d) => {
      const loc = (d.loc || []).filter((p) => p !== "body").join(".");
      fields[loc] = d.msg;
      return `${loc}: ${d.msg}`;
    });
    return new ApiError(status, lines.join("\n"), fields);
  }
  return new ApiError(status, typeof detail === "string" ? detail : `HTTP ${status}`, {});
}

export async function api(path, options = {}, retried = false) {
  if (!token()) {
    asking = asking || askToken().finally(() => { asking = null; });
    await asking;
  }
  const headers = { Authorization: `Bearer ${token()}`, ...(options.headers || {}) };
  if (options.json !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch(path, {
    method: options.method || "GET",
    headers,
    body: options.json !== undefined ? JSON.stringify(options.json) : undefined,
    signal: options.signal,
  });
  if (response.status === 401 && !retried) {
    sessionStorage.removeItem(TOKEN_KEY);
    return api(path, options, true);
  }
  if (!response.ok) {
    let body = null;
    try { body = await response.json(); } catch (e) { body = null; }
    throw errorOf(response.status, body);
  }
  return options.raw ? response : response.json();
}
