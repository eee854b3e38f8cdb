// The admin page: counts, agreement, gold accuracy, Table I, retraining, versions, export/import.
import { ApiError, request, sleep } from "./api.js";
import { cvTable } from "./cvtable.js";
import { el, replaceChildren, setText } from "./dom.js";
import { autoColumns, flatten, formatValue, percent, table } from "./tables.js";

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
  const headers = { ...(options.headers || {}), Authorization: `Bearer ${state.token}` };
  return request(path, { ...options, headers });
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
  await renderDescribeRound();
}

const DESCRIBE_ROUND_COLUMNS = [
  { key: "environment_id", label: "environment" },
  { key: "source", label: "written by", format: (v) => (v === "human" ? "a player" : "the model") },
  { key: "target", label: "target" },
  { key: "description", label: "description" },
  { key: "selections", label: "selections", numeric: true },
  { key: "correct", label: "with the target", numeric: true },
  { key: "share", label: "share correct", numeric: true, format: (v) => percent(v) },
];

/** The describe round's table: generated and human descriptions, how often identified correctly. */
async function renderDescribeRound() {
  const target = $("describe-round-table");
  try {
    const { body } = await adminRequest("/api/admin/description-stats");
    replaceChildren(target, table(body.rows, DESCRIBE_ROUND_COLUMNS, { className: "describe-round", empty: "No descriptions yet." }));
  } catch (error) {
    if (error instanceof ApiError && (error.status === 401 || error.status === 403)) throw error;
    replaceChildren(target, el("p", { class: "small" }, `Could not load this table: ${error.message}`));
  }
}

/** What adding the generated descriptions as tasks did, as one sentence. */
function generatedTasksSummary(body) {
  return `Model ${body.model_version} described ${body.generated} object(s): ` +
    `${body.added} new task(s) added, ${body.existing} description(s) were tasks already.`;
}

/** Store the serving model's generated descriptions as tasks, then redraw the table. */
async function addGeneratedTasks() {
  clearBanners();
  $("generated-tasks").disabled = true;
  setText("generated-tasks-result", "Describing every object…");
  try {
    const { body } = await adminRequest("/api/admin/generated-tasks", { method: "POST" });
    setText("generated-tasks-result", generatedTasksSummary(body));
    await refresh();
  } catch (error) {
    setText("generated-tasks-result", "");
    handleError(error, "Could not add the generated descriptions as tasks");
  } finally {
    $("generated-tasks").disabled = false;
  }
}

/** The first of the given keys the object has (not undefined). */
function pick(object, ...keys) {
  for (const key of keys) if (object && object[key] !== undefined) return object[key];
  return undefined;
}

const fixed = (digits) => (value) => (typeof value === "number" ? value.toFixed(digits) : formatValue(value));
const share = (value) => percent(value);

const ENVIRONMENT_COLUMNS = [
  { key: "environment_id", label: "environment" },
  { key: "tasks", label: "descriptions", numeric: true },
  { key: "human", label: "human selections", numeric: true },
  { key: "synthetic", label: "synthetic", numeric: true },
];
const PLAYER_COLUMNS = [
  { key: "display_name", label: "name" },
  { key: "player_id", label: "id", format: (v) => (String(v).length > 12 ? `${String(v).slice(0, 8)}…` : formatValue(v)) },
  { key: "synthetic", label: "synthetic" },
  { key: "gold_answered", label: "gold tasks", numeric: true },
  { key: "gold_accuracy", label: "gold accuracy", numeric: true, format: share },
];
const DESCRIPTION_COLUMNS = [
  { key: "environment_id", label: "environment" },
  { key: "description", label: "description" },
  { key: "human", label: "human", numeric: true },
  { key: "skips", label: "skips", numeric: true },
  { key: "alpha", label: "α MASI", numeric: true, format: fixed(3) },
  { key: "jaccard", label: "Jaccard", numeric: true, format: fixed(3) },
  { key: "synthetic", label: "seed", numeric: true },
  { key: "synthetic_alpha", label: "seed α", numeric: true, format: fixed(3) },
  { key: "synthetic_jaccard", label: "seed Jaccard", numeric: true, format: fixed(3) },
];
const MODEL_COLUMNS = [
  { key: "version", label: "version" },
  { key: "active", label: "" },
  { key: "created_at", label: "created (UTC)", format: (v) => formatValue(v).replace("T", " ").slice(0, 19) },
  { key: "n_identifications", label: "identifications", numeric: true },
  { key: "include_synthetic", label: "with seed" },
  { key: "metrics.t_lklh", label: "t_lklh", numeric: true, format: share },
  { key: "metrics.kl", label: "KL", numeric: true, format: fixed(3) },
  { key: "metrics.top1", label: "top-1", numeric: true, format: share },
  { key: "metrics.training_loss", label: "training loss", numeric: true, format: fixed(4) },
  { key: "metrics.fit_seconds", label: "fit [s]", numeric: true, format: fixed(2) },
  { key: "metrics.converged", label: "converged" },
];

/** The columns of `columns` that the rows have, plus any further keys the server sent. */
function columnsFor(rows, columns) {
  const flat = rows.map((row) => flatten(row));
  const known = new Set(columns.map((c) => c.key));
  const present = columns.filter((c) => flat.some((row) => row[c.key] !== undefined));
  const extra = autoColumns(flat).filter((c) => !known.has(c.key) && c.key !== "task_id");
  return [...present, ...extra];
}

/** The overall figures at the top. */
function renderFigures(stats) {
  const totals = pick(stats, "totals") || {};
  const agreement = pick(stats, "agreement") || {};
  const seed = pick(stats, "synthetic_agreement") || {};
  const figures = [
    ["human selections", totals.selections],
    ["skips", totals.skips],
    ["players", totals.players],
    ["descriptions (tasks)", totals.tasks],
    ["α MASI (people)", agreement.alpha],
    ["mean pairwise Jaccard (people)", agreement.jaccard],
    ["synthetic seed selections", totals.synthetic_selections],
    ["α MASI (seed)", seed.alpha],
    ["Jaccard (seed)", seed.jaccard],
  ];
  replaceChildren($("figures"), figures
    .filter(([, value]) => value !== undefined)
    .map(([label, value]) => el("div", {}, el("dt", {}, label), el("dd", {}, formatValue(value)))));
}

/** Every section built from /api/admin/stats. */
function renderStats(stats) {
  renderFigures(stats);
  const environments = pick(stats, "environments") || [];
  replaceChildren($("environments-table"), table(environments, columnsFor(environments, ENVIRONMENT_COLUMNS)));
  // people first, then the synthetic annotators of the seed
  const synthetic = (player) => Number(Boolean(player.synthetic));
  const players = [...(pick(stats, "players") || [])].sort((a, b) => synthetic(a) - synthetic(b));
  const playerColumns = columnsFor(players, PLAYER_COLUMNS);
  replaceChildren($("players-table"), table(players, playerColumns, { empty: "No players yet." }));
  renderDescriptions();
  const cv = pick(stats, "cross_validation");
  const cvElement = cvTable(cv);
  const none = el("p", { class: "small" }, "The active model has no cross-validation results yet.");
  const fallback = cv ? table(Array.isArray(cv) ? cv : [cv]) : none;
  replaceChildren($("cv-table"), cvElement || fallback);
}

/** The per-description table, filtered by the search box. */
function renderDescriptions() {
  const rows = pick(state.stats, "descriptions") || [];
  const needle = $("description-filter").value.trim().toLowerCase();
  const matches = (row) => `${row.environment_id} ${row.description}`.toLowerCase().includes(needle);
  const shown = needle ? rows.filter(matches) : rows;
  const empty = needle ? "No description matches." : "No descriptions yet.";
  replaceChildren($("descriptions-table"), table(shown, columnsFor(rows, DESCRIPTION_COLUMNS), { empty }));
}

/** The model version history. */
function renderModels(models) {
  const active = models.find((m) => m.active);
  setText("active-version", active ? active.version : "none");
  const rows = models.map((m) => ({ ...m, active: m.active ? "active" : "" }));
  replaceChildren($("models-table"), table(rows, columnsFor(rows, MODEL_COLUMNS), { empty: "No model versions yet." }));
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
        await refresh(); // the new version's figures first, then the announcement
        finishJob(job);
        break;
      }
      await sleep(POLL_MS);
    }
  } catch (error) {
    if (error instanceof ApiError && error.status === 404) forgetJob(); // e.g. after a server restart
    handleError(error, "Lost track of the retrain job");
  } finally {
    state.polling = false;
    $("retrain").disabled = false;
  }
}

/** Stop following the stored job after a reload. */
function forgetJob() {
  try {
    sessionStorage.removeItem(JOB_KEY);
  } catch {
    // nothing stored
  }
}

/** A job ended: say how. */
function finishJob(job) {
  forgetJob();
  if (job.state === "done") showNotice(`Retraining done: model ${job.model_version} is now active.`);
  else showError(`Retraining failed: ${job.message.replace(/\.$/, "")}. The previous model stays active.`);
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

/** What an import stored: selections and human descriptions, new and already present. */
function importSummary(body) {
  const described = body.human_descriptions_imported || 0;
  const describedSkipped = body.human_descriptions_skipped || 0;
  const selections = body.imported - described;
  const skipped = body.skipped_duplicates - describedSkipped;
  return `Imported ${selections} selection(s) and ${described} human description(s); ` +
    `skipped ${skipped} selection(s) and ${describedSkipped} description(s) already present.`;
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
    setText("import-result", importSummary(body));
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
  $("generated-tasks").addEventListener("click", addGeneratedTasks);
  const token = storedToken();
  if (token) signIn(token);
  else signOut();
}

init();
