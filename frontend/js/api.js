// JSON over fetch, with errors a page can show: ApiError carries the server's
// {"detail": ...}; NetworkError means the request may not have reached the server.

export class ApiError extends Error {
  constructor(status, detail, retryAfterSeconds = null) {
    super(detail);
    this.status = status;
    this.detail = detail;
    this.retryAfterSeconds = retryAfterSeconds;
  }
}

const MAX_RETRY_AFTER_S = 60;

/** The Retry-After header in seconds (numbers only), or null. */
function retryAfter(response) {
  const seconds = Number(response.headers.get("Retry-After"));
  return Number.isFinite(seconds) && seconds > 0 ? Math.min(seconds, MAX_RETRY_AFTER_S) : null;
}

export class NetworkError extends Error {}

/** The human-readable text of a FastAPI error body (a string, or a list of validation errors). */
export function detailText(body, status) {
  const detail = body && body.detail;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail
      .map((item) => (item && item.msg ? `${(item.loc || []).slice(1).join(".")}: ${item.msg}` : String(item)))
      .join("; ");
  }
  return `The server answered ${status}.`;
}

/** Call the API: returns {status, body}; throws ApiError on 4xx/5xx and NetworkError on no answer. */
export async function request(path, { method = "GET", json, body, headers = {}, signal } = {}) {
  const init = { method, headers: { Accept: "application/json", ...headers }, signal };
  if (json !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(json);
  } else if (body !== undefined) {
    init.body = body;
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (error) {
    if (error.name === "AbortError") throw error;
    throw new NetworkError(`Could not reach the server (${error.message}).`);
  }
  const text = await response.text();
  let parsed = null;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = null;
    }
  }
  if (!response.ok) throw new ApiError(response.status, detailText(parsed, response.status), retryAfter(response));
  return { status: response.status, body: parsed, response };
}

/** Wait ms milliseconds. */
export function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}

/** Whether an error is worth retrying with the same request (no answer, 5xx, 429). */
export function isTransient(error) {
  return error instanceof NetworkError || (error instanceof ApiError && (error.status >= 500 || error.status === 429));
}

/**
 * Send the same request again on transient failures (the caller keeps the body,
 * and so the client id, identical, so the server can deduplicate).
 * onRetry(attempt, error) is called before each new attempt.
 */
export async function requestWithRetry(path, options, { delays = [500, 1000, 2000, 4000, 8000], onRetry } = {}) {
  for (let attempt = 0; ; attempt += 1) {
    try {
      return await request(path, options);
    } catch (error) {
      if (!isTransient(error) || attempt >= delays.length) throw error;
      if (onRetry) onRetry(attempt + 1, error);
      await sleep(Math.max(delays[attempt], (error.retryAfterSeconds || 0) * 1000));
    }
  }
}
