// The admin page: counts, agreement, gold accuracy, Table I, retraining, versions, export/import.
import { ApiError, request, sleep } from "./api.js";
import { cvTable } from "./cvtable.js";
import { el, replaceChildren, setText } from "./dom.js";
import { formatValue, percent, table } from "./tables.js";

const TOKEN_KEY = "deixis.adminToken";
const JOB_KEY = "deixis.retrainJob";
const POLL_MS = 500;

const $ = (id) => document.getElementById(id);
const state = { token: null, stats: null, polling: false };

// ---- token (sessionStorage: this tab only) ------------------------------------

/** The admin token of this tab, or null. */
function storedToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY);
  } catch {
    return null;
  }
}

/** Keep (or, with null, forget) the admin token for this tab. */
function storeToken(token) {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    // storage disabled: the token lives in memory only
  }
  state.token = token;
}

/** Call an admin route with the bearer token. */
function adminRequest(path, options = {}) {
  return request(path, { ...options, headers: { ...(options.headers || {}), Authorization: `Bearer ${state.token}` } });
}

// ---- banners -------------------------------------------------------------------

/** Show an error (as text). */
function showError(message) {
  setText("error", message).hidden = false;
}

/** Show a notice (as text). */
function showNotice(message) {
  setText("notice", message).hidden = false;
}

/** Hide both banners. */
function clearBanners() {
  $("error").hidden = true;
  $("notice").hidden = true;
}

/** The token was refused: back to the login form with the server's reason. */
function signOut(reason = "") {
  storeToken(null);
  $("dashboard").hidden = true;
  $("sign-out").hidden = true;
  $("login").hidden = false;
  $("admin-token").value = "";
  $("admin-token").focus();
  if (reason) showError(reason);
}

/** Handle an error from an admin call: 401/403 sign out, everything else is shown. */
function handleError(error, what) {
  if (error instanceof ApiError && (error.status === 401 || error.status === 403)) {
    signOut(`The admin token was refused (${error.detail}). Enter the right one.`);
  } else showError(`${what}: ${error.message}`);
}

// ---- loading and rendering -------------------------------------------------------

/** Sign in: check the token by loading the statistics. */
async function signIn(token) {
  clearBanners();
  storeToken(token);
  $("login-button").disabled = true;
  try {
    await refresh();
    $("login").hidden = true;
    $("dashboard").hidden = false;
    $("sign-out").hidden = false;
    resumeJob();
  } catch (error) {
    handleError(error, "Could not sign in");
  } finally {
    $("login-button").disabled = false;
  }
}

/** Reload the statistics and the model versions and redraw everything. */
async function refresh() {
  const [stats, models] = await Promise.all([
    adminRequest("/api/admin/stats").then((r) => r.body),
    adminRequest("/api/admin/models").then((r) => r.body),
  ]);
  state.stats = stats;
  renderStats(stats);
  renderModels(models);
}

/** The first of the given keys the object has (not undefined). */
function pick(object, ...keys) {
  for (const key of keys) if (object && object[key] !== undefined) return object[key];
  return undefined;
}

/** The overall figures at the top. */
function renderFigures(stats) {
  const agreement = pick(stats, "agreement", "overall_agreement") || {};
  const totals = pick(stats, "totals", "counts") || stats;
  const figures = [
    ["selections", pick(totals, "n_selections", "selections", "human_selections")],
    ["players", pick(totals, "n_players", "players_count", "annotators")],
    ["alpha (MASI)", pick(agreement, "alpha_masi", "krippendorff_alpha", "alpha")],
    ["mean pairwise Jaccard", pick(agreement, "mean_jaccard", "mean_pairwise_jaccard", "jaccard")],
  ];
  replaceChildren($("figures"), figures
    .filter(([, value]) => value !== undefined && typeof value !== "object")
    .map(([label, value]) => el("div", {}, el("dt", {}, label), el("dd", {}, formatValue(value)))));
}

/** Every section built from /api/admin/stats. */
function renderStats(stats) {
  renderFigures(stats);
  replaceChildren($("environments-table"), table(pick(stats, "environments", "per_environment") || []));
  const players = (pick(stats, "players", "per_player") || []).map((p) => ({
    ...p,
    gold_accuracy: typeof p.gold_accuracy === "number" ? percent(p.gold_accuracy) : p.gold_accuracy,
  }));
  replaceChildren($("players-table"), table(players, null, { empty: "No players yet." }));
  renderDescriptions();
  const cv = pick(stats, "cross_validation", "cv", "table_one");
  const cvElement = cvTable(cv);
  replaceChildren($("cv-table"), cvElement || (cv ? table(Array.isArray(cv) ? cv : [cv]) : el("p", { class: "small" }, "The active model has no cross-validation results yet.")));
}

/** The per-description table, filtered by the search box. */
function renderDescriptions() {
  const rows = pick(state.stats, "descriptions", "per_description") || [];
  const needle = $("description-filter").value.trim().toLowerCase();
  const shown = needle ? rows.filter((row) => JSON.stringify(Object.values(row)).toLowerCase().includes(needle)) : rows;
  replaceChildren($("descriptions-table"), table(shown, null, { empty: needle ? "No description matches." : "No descriptions yet." }));
}

/** The model version history. */
function renderModels(models) {
  const active = models.find((m) => m.active);
  setText("active-version", active ? active.version : "none");
  const rows = models.map((m) => ({ ...m, active: m.active ? "active" : "" }));
  replaceChildren($("models-table"), table(rows, null, { empty: "No model versions yet." }));
}

// ---- retraining ------------------------------------------------------------------

/** Start a retrain job and follow it. */
async function retrain() {
  clearBanners();
  $("retrain").disabled = true;
  try {
    const { body } = await adminRequest("/api/admin/retrain", {
      method: "POST",
      json: { include_synthetic: $("include-synthetic").checked },
    });
    try {
      sessionStorage.setItem(JOB_KEY, String(body.job_id));
    } catch {
      // not resumable after a reload, still followed now
    }
    await followJob(body.job_id);
  } catch (error) {
    handleError(error, "Could not start retraining");
    $("retrain").disabled = false;
  }
}

/** Show a job's progress bar and message. */
function showJob(job) {
  $("job").hidden = false;
  const share = Math.max(0, Math.min(1, Number(job.progress) || 0));
  $("job-bar").style.width = `${(share * 100).toFixed(0)}%`;
  $("job-progress").setAttribute("aria-valuenow", (share * 100).toFixed(0));
  $("job").dataset.state = job.state;
  setText("job-status", `${job.state} · ${(share * 100).toFixed(0)} %${job.message ? ` · ${job.message}` : ""}`);
}

/** Poll a job until it is done or failed, then refresh the page's figures. */
async function followJob(jobId) {
  if (state.polling) return;
  state.polling = true;
  $("retrain").disabled = true;
  try {
    for (;;) {
      const { body: job } = await adminRequest(`/api/admin/retrain/${encodeURIComponent(jobId)}`);
      showJob(job);
      if (job.state === "done" || job.state === "failed") {
        finishJob(job);
        break;
      }
      await sleep(POLL_MS);
    }
    await refresh();
  } catch (error) {
    handleError(error, "Lost track of the retrain job");
  } finally {
    state.polling = false;
    $("retrain").disabled = false;
  }
}

/** A job ended: say how. */
function finishJob(job) {
  try {
    sessionStorage.removeItem(JOB_KEY);
  } catch {
    // nothing stored
  }
  if (job.state === "done") showNotice(`Retraining done: model ${job.model_version} is now active.`);
  else showError(`Retraining failed: ${job.message}. The previous model stays active.`);
}

/** After a reload, keep following a job this tab started. */
function resumeJob() {
  let jobId = null;
  try {
    jobId = sessionStorage.getItem(JOB_KEY);
  } catch {
    return;
  }
  if (jobId) followJob(jobId);
}

// ---- export and import -------------------------------------------------------------

/** The file name from a Content-Disposition header, or the fallback. */
function fileNameFrom(response, fallback) {
  const match = /filename="?([^";]+)"?/i.exec(response.headers.get("Content-Disposition") || "");
  return match ? match[1] : fallback;
}

/** Download an export with the bearer token (a plain link cannot send the header). */
async function download(event) {
  event.preventDefault();
  const link = event.currentTarget;
  clearBanners();
  try {
    const response = await fetch(link.getAttribute("href"), { headers: { Authorization: `Bearer ${state.token}` } });
    if (!response.ok) {
      const body = await response.json().catch(() => null);
      throw new ApiError(response.status, (body && body.detail) || `The server answered ${response.status}.`);
    }
    const url = URL.createObjectURL(await response.blob());
    const save = el("a", { href: url, download: fileNameFrom(response, link.getAttribute("download")) });
    document.body.append(save);
    save.click();
    save.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (error) {
    handleError(error, "Export failed");
  }
}

/** Upload a JSON Lines file as exported. */
async function importFile(event) {
  event.preventDefault();
  clearBanners();
  const file = $("import-file").files[0];
  if (!file) {
    showError("Choose a JSON Lines file to import first.");
    return;
  }
  const form = new FormData();
  form.append("file", file, file.name);
  $("import-button").disabled = true;
  setText("import-result", `Importing ${file.name}…`);
  try {
    const { body } = await adminRequest("/api/admin/import", { method: "POST", body: form });
    setText("import-result", `Imported ${body.imported} selection(s); skipped ${body.skipped_duplicates} already present.`);
    await refresh();
  } catch (error) {
    setText("import-result", "");
    handleError(error, `Import of ${file.name} failed`);
  } finally {
    $("import-button").disabled = false;
  }
}

// ---- wiring ---------------------------------------------------------------------------

/** Wire up the page and sign in with the tab's token if there is one. */
function init() {
  $("login-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const token = $("admin-token").value.trim();
    if (token) signIn(token);
  });
  $("sign-out").addEventListener("click", () => {
    clearBanners();
    signOut();
  });
  $("refresh").addEventListener("click", () => refresh().catch((error) => handleError(error, "Refresh failed")));
  $("retrain").addEventListener("click", retrain);
  $("description-filter").addEventListener("input", renderDescriptions);
  $("export-jsonl").addEventListener("click", download);
  $("export-csv").addEventListener("click", download);
  $("import-form").addEventListener("submit", importFile);
  const token = storedToken();
  if (token) signIn(token);
  else signOut();
}

init();
