// The annotation game: one task at a time, click every object that could be meant.
import { ApiError, requestWithRetry } from "./api.js";
import { fetchDescribeEvery, initDescribeRound, startDescribeRound } from "./describe.js";
import { setText, showOnly } from "./dom.js";
import { clientToImage, hitTest, viewBox } from "./geometry.js";
import { PIXEL_CENTRE, drawOutlines, fitCanvas } from "./outlines.js";
import { uuid4 } from "./uuid.js";
import { readable } from "./words.js";

const SECTIONS = ["start", "play-area", "describe-area", "done"];
const PLAYER_KEY = "deixis.player";
const TAP_SLOP_PX = 10; // a pointer that moved further than this was a drag or scroll, not a click
const TOLERANCE_PX = { touch: 14, pen: 8, mouse: 3 }; // how near an outline a click may land
const FEEDBACK_WIDTH_PX = 260;

const $ = (id) => document.getElementById(id);

const state = {
  player: null,
  task: null,
  selected: [], // object ids in the order they were selected
  history: [], // object ids toggled, one per click, for undo
  hover: null,
  busy: false,
  imageReady: false,
  pointer: null, // the pointerdown that may become a click
  pending: null, // {key, clientId} of a submit whose answer never arrived
  view: null, // the part of the image shown, {x, y, width, height} in image pixels
  round: 0, // rounds started on this page (identification and describe)
  describeEvery: 0, // every n-th round is a describe round (0: never), from the server
};

// ---- player identity (token kept in localStorage) -------------------------

/** The stored player, or null when there is none or it is unreadable. */
function loadPlayer() {
  try {
    const player = JSON.parse(localStorage.getItem(PLAYER_KEY));
    return player && typeof player.token === "string" ? player : null;
  } catch {
    return null;
  }
}

/** Keep the player (and its token) for the next visit. */
function savePlayer(player) {
  try {
    localStorage.setItem(PLAYER_KEY, JSON.stringify(player));
  } catch {
    // storage disabled: the game still works for this visit
  }
}

/** Forget the stored player. */
function forgetPlayer() {
  try {
    localStorage.removeItem(PLAYER_KEY);
  } catch {
    // nothing stored
  }
  state.player = null;
}

/** The header that authenticates the player's calls. */
function playerHeaders() {
  return { "X-Player-Token": state.player.token };
}

// ---- banners ---------------------------------------------------------------

/** Show an error a person can act on (as text). */
function showError(message) {
  setText("error", message).hidden = false;
}

/** Hide the error banner. */
function clearError() {
  $("error").hidden = true;
}

/** Show a passing notice (as text); it hides itself after ms unless ms is 0. */
function showNotice(message, ms = 0) {
  const notice = setText("notice", message);
  notice.hidden = false;
  clearTimeout(showNotice.timer);
  if (ms) showNotice.timer = setTimeout(() => (notice.hidden = true), ms);
}

/** Hide the notice banner. */
function clearNotice() {
  $("notice").hidden = true;
}

/** Whether an error means the player token is no longer valid. */
function isAuthError(error) {
  return error instanceof ApiError && (error.status === 401 || error.status === 403);
}

// ---- start screen ----------------------------------------------------------

/** Show the start screen (with the returning player's name if one is stored). */
function showStart() {
  state.player = loadPlayer();
  $("returning").hidden = !state.player;
  $("join").hidden = Boolean(state.player);
  if (state.player) setText("returning-name", state.player.display_name || "anonymous player");
  showOnly(SECTIONS, "start");
  if (!state.player) $("display-name").focus();
}

/** Create a player (display name or null for anonymous) and start playing. */
async function join(displayName) {
  clearError();
  setStartEnabled(false);
  try {
    const { body } = await requestWithRetry("/api/players", { method: "POST", json: { display_name: displayName } });
    state.player = { player_id: body.player_id, token: body.token, display_name: body.display_name };
    savePlayer(state.player);
    await loadNextTask();
  } catch (error) {
    showError(`Could not start the game: ${error.message}`);
  } finally {
    setStartEnabled(true);
  }
}

/** Enable or disable the start screen's buttons. */
function setStartEnabled(enabled) {
  for (const id of ["play", "play-anonymous", "continue", "forget"]) $(id).disabled = !enabled;
}

/** The player's token stopped working: start over with a message. */
function restartAfterAuthError() {
  forgetPlayer();
  showStart();
  showError("Your player session is no longer valid. Please start again (your earlier answers are kept).");
}

// ---- tasks -----------------------------------------------------------------

/** The next round: every describeEvery-th one is a describe round, the others identification. */
async function loadNextTask() {
  state.round += 1;
  if (state.describeEvery > 0 && state.round % state.describeEvery === 0) {
    state.task = null;
    clearError();
    const hooks = {
      headers: playerHeaders,
      show: () => showOnly(SECTIONS, "describe-area"),
      onDone: loadNextTask,
      onAuthError: restartAfterAuthError,
      showError,
      showNotice,
      clearError,
    };
    if (await startDescribeRound(hooks)) return;
  }
  await loadIdentificationTask();
}

/** Fetch the next identification task and show it, or the end screen when there are none left. */
async function loadIdentificationTask() {
  setBusy(true);
  try {
    const { body } = await requestWithRetry("/api/tasks/next", { headers: playerHeaders() }, {
      onRetry: (attempt) => showNotice(`Connection problem, retrying (attempt ${attempt + 1})…`),
    });
    clearNotice();
    showTask(body);
  } catch (error) {
    if (isAuthError(error)) restartAfterAuthError();
    else if (error instanceof ApiError && error.status === 404) showDone(error.detail);
    else showError(`Could not load the next task: ${error.message} Reload the page to try again.`);
  } finally {
    setBusy(false);
  }
}

/** Show a task: its description, image and outlines; selection starts empty. */
function showTask(task) {
  state.task = task;
  state.selected = [];
  state.history = [];
  state.hover = null;
  state.pending = null;
  state.imageReady = false;
  setText("description", readable(task.description)); // "red next_to blue" reads "red next to blue"
  if (task.progress) showProgress(task.progress);
  const stage = $("stage");
  stage.dataset.taskId = String(task.task_id);
  state.view = viewBox(task.objects, task.image_width, task.image_height);
  showView(stage, state.view, task);
  const image = $("scene-image");
  image.alt = `A table with ${task.objects.length} objects`;
  const ready = () => {
    if (state.task !== task || state.imageReady) return;
    state.imageReady = true;
    stage.dataset.ready = "true";
    layoutOverlay();
  };
  image.onload = ready;
  image.onerror = () => showError("The environment image did not load. Reload the page to try again.");
  stage.dataset.ready = "false";
  clearOverlay(); // no old outlines over the image while the next one loads
  image.src = task.image_url;
  // the same image again (another description of the same environment) may not fire load
  if (image.complete && image.naturalWidth > 0) ready();
  updateSelectionStatus();
  showOnly(SECTIONS, "play-area");
}

/** Show the end screen. */
function showDone(detail) {
  state.task = null;
  if (detail) setText("done-text", `${detail.charAt(0).toUpperCase()}${detail.slice(1)}`.replace(/\.?$/, "."));
  showOnly(SECTIONS, "done");
}

/** Update the progress bar ("12 of 30"). */
function showProgress({ done, goal }) {
  const fraction = goal > 0 ? Math.min(1, done / goal) : 0;
  $("progress-bar").style.width = `${(fraction * 100).toFixed(1)}%`;
  const progress = $("progress");
  progress.setAttribute("aria-valuenow", String(done));
  progress.setAttribute("aria-valuemax", String(goal));
  const reached = done >= goal && goal > 0;
  const text = reached ? `${done} of ${goal}: goal reached, thank you! Keep going if you like.` : `${done} of ${goal}`;
  setText("progress-text", text);
}

/** Enable or disable every game control while a request is on its way. */
function setBusy(busy) {
  state.busy = busy;
  for (const id of ["submit", "undo", "none", "skip"]) $(id).disabled = busy;
  $("stage").classList.toggle("busy", busy);
}

// ---- selecting objects -----------------------------------------------------

/** Show the view (part of the image) in the stage: the image is scaled and shifted inside it. */
function showView(stage, view, task) {
  $("play-area").style.setProperty("--aspect", String(view.width / view.height));
  stage.dataset.view = [view.x, view.y, view.width, view.height].map((v) => v.toFixed(2)).join(",");
  const image = $("scene-image");
  image.style.width = `${(100 * task.image_width) / view.width}%`;
  image.style.left = `${(-100 * view.x) / view.width}%`;
  image.style.top = `${(-100 * view.y) / view.height}%`;
}

/** Size the overlay canvas to the displayed image and redraw it. */
function layoutOverlay() {
  if (!state.task || !state.imageReady) return;
  const rect = $("stage").getBoundingClientRect();
  fitCanvas($("overlay"), rect.width, rect.height);
  redraw();
}

/** Blank the overlay canvas. */
function clearOverlay() {
  const canvas = $("overlay");
  canvas.getContext("2d").clearRect(0, 0, canvas.width, canvas.height);
}

/** Redraw the outlines: selected, hovered, the rest faint. */
function redraw() {
  const { task } = state;
  if (!task || !state.imageReady) return;
  drawOutlines($("overlay"), task.objects, state.view, (id) => {
    if (state.selected.includes(id)) return "selected";
    return id === state.hover ? "hover" : "idle";
  });
}

/** The object under a pointer event, or null. */
function objectAt(event) {
  const { task } = state;
  const rect = $("overlay").getBoundingClientRect();
  if (!rect.width || !rect.height) return null;
  const [x, y] = clientToImage(event.clientX, event.clientY, rect, state.view);
  const tolerance = ((TOLERANCE_PX[event.pointerType] ?? 3) * state.view.width) / rect.width;
  return hitTest(task.objects, x - PIXEL_CENTRE, y - PIXEL_CENTRE, tolerance);
}

/** Select an object, or deselect it if it is selected. */
function toggle(id) {
  const index = state.selected.indexOf(id);
  if (index >= 0) state.selected.splice(index, 1);
  else state.selected.push(id);
  updateSelectionStatus();
  redraw();
}

/** A click on an object: toggle it and remember the click for undo. */
function clickObject(id) {
  clearError();
  toggle(id);
  state.history.push(id);
}

/** Undo the last click (select or deselect). */
function undo() {
  if (state.busy || !state.task) return;
  const id = state.history.pop();
  if (id === undefined) {
    showNotice("Nothing to undo.", 1500);
    return;
  }
  toggle(id);
}

/** Say how many objects are selected. */
function updateSelectionStatus() {
  const n = state.selected.length;
  setText("selection-status", n === 0 ? "Nothing selected yet." : `${n} object${n === 1 ? "" : "s"} selected.`);
  $("stage").dataset.selected = state.selected.join(",");
}

/** pointerdown: remember where it started (only the primary button or touch). */
function onPointerDown(event) {
  if (!event.isPrimary || event.button !== 0) return;
  state.pointer = { id: event.pointerId, x: event.clientX, y: event.clientY };
}

/** pointerup: a click if the pointer barely moved. */
function onPointerUp(event) {
  const start = state.pointer;
  state.pointer = null;
  if (!start || start.id !== event.pointerId || state.busy || !state.task || !state.imageReady) return;
  if (Math.hypot(event.clientX - start.x, event.clientY - start.y) > TAP_SLOP_PX) return;
  const id = objectAt(event);
  if (id !== null) clickObject(id);
}

/** pointermove (mouse, pen): highlight the object under the pointer. */
function onPointerMove(event) {
  if (!state.task || !state.imageReady || event.pointerType === "touch") return;
  const id = objectAt(event);
  $("overlay").style.cursor = id === null ? "default" : "pointer";
  if (id !== state.hover) {
    state.hover = id;
    redraw();
  }
}

/** The pointer left the image: no hover highlight. */
function onPointerLeave() {
  state.pointer = null;
  if (state.hover !== null) {
    state.hover = null;
    redraw();
  }
}

// ---- submitting --------------------------------------------------------------

/**
 * The client id for this answer: a fresh one per submit, but the same one again
 * when the very same answer is re-sent after its response was lost, so the
 * server can recognise the repeat.
 */
function clientIdFor(payloadKey) {
  if (!state.pending || state.pending.key !== payloadKey) state.pending = { key: payloadKey, clientId: uuid4() };
  return state.pending.clientId;
}

/** Send the answer ("selected", "none" or "skip"), show feedback, load the next task. */
async function submit(outcome) {
  const { task } = state;
  if (state.busy || !task || !state.imageReady) return;
  if (outcome === "selected" && state.selected.length === 0) {
    showNotice("Click at least one object, or press N if no object fits.", 3000);
    return;
  }
  const selected = outcome === "selected" ? [...state.selected] : [];
  const key = JSON.stringify([task.task_id, outcome, [...selected].sort()]);
  const payload = { task_id: task.task_id, outcome, selected, client_id: clientIdFor(key) };
  clearError();
  setBusy(true);
  let body;
  try {
    ({ body } = await requestWithRetry("/api/selections", { method: "POST", json: payload, headers: playerHeaders() }, {
      onRetry: (attempt) => showNotice(`Connection problem, sending your answer again (attempt ${attempt + 1})…`),
    }));
  } catch (error) {
    setBusy(false);
    handleSubmitError(error);
    return;
  }
  clearNotice();
  state.pending = null;
  state.task = null; // answered: nothing more to click or send until the next task is shown
  showFeedback(task, outcome, selected, body.model_guess);
  if (body.progress) showProgress(body.progress);
  await loadNextTask();
}

/** A submit failed for good: explain, and keep the selection so the player can retry. */
function handleSubmitError(error) {
  clearNotice();
  if (isAuthError(error)) restartAfterAuthError();
  else if (error instanceof ApiError && (error.status === 404 || error.status === 409)) {
    showNotice(`${error.detail} Moving on to the next task.`, 4000);
    loadNextTask();
  } else showError(`Your answer was not saved: ${error.message} Press Submit to try again.`);
}

// ---- feedback (after a submit only) ------------------------------------------

/** Show the player's choice beside the model's guess for the task just answered. */
function showFeedback(task, outcome, selected, guess) {
  const guessId = guess && guess.object_id;
  const canvas = $("feedback-canvas");
  const view = state.view;
  const height = (FEEDBACK_WIDTH_PX * view.height) / view.width;
  fitCanvas(canvas, FEEDBACK_WIDTH_PX, height);
  const styleOf = (id) => [selected.includes(id) ? "selected" : "idle", id === guessId ? "guess" : null];
  const size = { width: task.image_width, height: task.image_height };
  drawOutlines(canvas, task.objects, view, styleOf, $("scene-image"), size);
  setText("feedback-description", readable(task.description));
  const you = {
    selected: `You chose ${selected.length} object${selected.length === 1 ? "" : "s"} (pink)`,
    none: "You said no object fits",
    skip: "You skipped this one",
  };
  setText("feedback-you", you[outcome]);
  $("feedback-you-swatch").hidden = outcome !== "selected";
  const probability = guess && guess.probabilities ? guess.probabilities[guessId] : undefined;
  const percent = typeof probability === "number" ? `, ${Math.round(probability * 100)} % sure` : "";
  setText("feedback-model", guessId ? `The model's guess (dashed cyan)${percent}` : "The model made no guess");
  setText("feedback-verdict", verdict(outcome, selected, guessId));
  $("feedback").hidden = false;
}

/** One sentence comparing the player's answer with the model's guess. */
function verdict(outcome, selected, guessId) {
  if (!guessId || outcome === "skip") return "";
  if (outcome === "none") return "Noted that nothing fits; the model always picks one object anyway.";
  if (selected.includes(guessId)) return "The model agrees with you.";
  return "The model guessed differently; answers like yours teach it.";
}

// ---- keys and wiring ---------------------------------------------------------

const KEY_ACTIONS = {
  Enter: () => submit("selected"),
  " ": () => submit("selected"),
  Backspace: undo,
  z: undo,
  n: () => submit("none"),
  s: () => submit("skip"),
};

/** Keyboard shortcuts while playing (not while typing in a field). */
function onKeyDown(event) {
  if ($("play-area").hidden || event.ctrlKey || event.metaKey || event.altKey) return;
  if (event.target.closest && event.target.closest("input, textarea, select")) return;
  const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
  // Enter/Space on a button or link reached with Tab activate that control, as usual
  const onControl = event.target.closest && event.target.closest("button, a[href], summary");
  if ((key === "Enter" || key === " ") && onControl) return;
  const action = KEY_ACTIONS[key];
  if (!action) return;
  event.preventDefault();
  if (!event.repeat) action();
}

/** After a mouse or touch click on a button, drop its focus so Enter/Space mean "submit" again. */
function blurAfterPointerClick(event) {
  if (event.detail > 0) event.currentTarget.blur();
}

/** Wire up every control. */
function init() {
  $("join").addEventListener("submit", (event) => {
    event.preventDefault();
    const name = $("display-name").value.trim();
    join(name || null);
  });
  $("play-anonymous").addEventListener("click", () => join(null));
  $("continue").addEventListener("click", () => {
    clearError();
    loadNextTask();
  });
  $("forget").addEventListener("click", () => {
    forgetPlayer();
    showStart();
  });
  const actions = { submit: () => submit("selected"), undo, none: () => submit("none"), skip: () => submit("skip") };
  for (const [id, action] of Object.entries(actions)) {
    $(id).addEventListener("click", (event) => {
      blurAfterPointerClick(event);
      action();
    });
  }
  const overlay = $("overlay");
  overlay.addEventListener("pointerdown", onPointerDown);
  overlay.addEventListener("pointerup", onPointerUp);
  overlay.addEventListener("pointercancel", () => (state.pointer = null));
  overlay.addEventListener("pointermove", onPointerMove);
  overlay.addEventListener("pointerleave", onPointerLeave);
  document.addEventListener("keydown", onKeyDown);
  new ResizeObserver(layoutOverlay).observe($("stage"));
  initDescribeRound();
  fetchDescribeEvery().then((every) => (state.describeEvery = every));
  showStart();
}

init();
