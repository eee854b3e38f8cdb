// The describe round: the player describes the highlighted object with lexicon words (chips)
// and sees which object the model thinks the description means. Server strings go in as text.
import { ApiError, requestWithRetry } from "./api.js";
import { el, replaceChildren, setText } from "./dom.js";
import { viewBox } from "./geometry.js";
import { drawOutlines, fitCanvas } from "./outlines.js";
import { uuid4 } from "./uuid.js";

export const MAX_WORDS = 4;

const $ = (id) => document.getElementById(id);

const round = {
  task: null,
  words: [], // lexicon words in the order they were clicked
  view: null,
  imageReady: false,
  busy: false,
  answer: null, // the model's reading once submitted
  pending: null, // {key, clientId} of a submit whose answer never arrived
  hooks: null, // {headers, show, onDone, onAuthError, showError, showNotice, clearError}
};

/** How often the game plays a describe round (every n-th round; 0: never), from the server. */
export async function fetchDescribeEvery() {
  try {
    const { body } = await requestWithRetry("/api/describe-tasks/config", {}, { delays: [500, 1000] });
    return Number.isInteger(body.describe_every) && body.describe_every > 0 ? body.describe_every : 0;
  } catch {
    return 0; // without the setting the game plays identification rounds only
  }
}

/**
 * Play one describe round in the #describe-area section; hooks.onDone() is called when the
 * player moves on (after the feedback, or by skipping). Resolves false if there was no round.
 */
export async function startDescribeRound(hooks) {
  round.hooks = hooks;
  let task;
  try {
    ({ body: task } = await requestWithRetry("/api/describe-tasks/next", { headers: hooks.headers() }));
  } catch (error) {
    if (error instanceof ApiError && (error.status === 401 || error.status === 403)) hooks.onAuthError();
    return false; // no describe round now: the game goes on with an identification task
  }
  showRound(task);
  return true;
}

/** Show the environment with the target highlighted and the lexicon as chips. */
function showRound(task) {
  Object.assign(round, { task, words: [], imageReady: false, busy: false, answer: null, pending: null });
  round.hooks.show();
  const area = $("describe-area");
  round.view = viewBox(task.objects, task.image_width, task.image_height);
  area.style.setProperty("--aspect", String(round.view.width / round.view.height));
  const stage = $("describe-stage");
  stage.dataset.environmentId = task.environment_id;
  stage.dataset.target = task.target.id;
  stage.dataset.ready = "false";
  const image = $("describe-image");
  image.style.width = `${(100 * task.image_width) / round.view.width}%`;
  image.style.left = `${(-100 * round.view.x) / round.view.width}%`;
  image.style.top = `${(-100 * round.view.y) / round.view.height}%`;
  image.alt = `A table with ${task.objects.length} objects; the one to describe is outlined in pink`;
  const ready = () => {
    if (round.task !== task || round.imageReady) return;
    round.imageReady = true;
    stage.dataset.ready = "true";
    layout();
  };
  image.onload = ready;
  image.src = task.image_url;
  if (image.complete && image.naturalWidth > 0) ready();
  showChips(task.lexicon);
  $("describe-feedback").hidden = true;
  $("describe-controls").hidden = false;
  updateWords();
}

/** One toggle button per lexicon word. */
function showChips(lexicon) {
  const chips = lexicon.map((word) =>
    el("button", { type: "button", class: "chip", "aria-pressed": "false", dataset: { word }, onclick: () => toggleWord(word) }, word),
  );
  replaceChildren($("describe-chips"), chips);
}

/** Add a word to the description, or remove it if it is there. */
function toggleWord(word) {
  if (round.busy || round.answer) return;
  round.hooks.clearError();
  const index = round.words.indexOf(word);
  if (index >= 0) round.words.splice(index, 1);
  else if (round.words.length < MAX_WORDS) round.words.push(word);
  else round.hooks.showNotice(`At most ${MAX_WORDS} words: click a chosen word to remove it.`, 3000);
  updateWords();
}

/** Show the description built so far and which chips are pressed. */
function updateWords() {
  const { words } = round;
  setText("describe-words", words.length ? words.join(" ") : "(click words below)");
  $("describe-stage").dataset.words = words.join(" ");
  for (const chip of $("describe-chips").children) {
    const on = words.includes(chip.dataset.word);
    chip.setAttribute("aria-pressed", String(on));
    chip.disabled = round.busy || Boolean(round.answer) || (!on && words.length >= MAX_WORDS);
  }
  $("describe-submit").disabled = round.busy || words.length === 0;
  $("describe-skip").disabled = round.busy;
}

/** Size the canvas to the displayed image and draw the target (and, after submit, the model's pick). */
function layout() {
  if (!round.task || !round.imageReady || $("describe-area").hidden) return;
  const rect = $("describe-stage").getBoundingClientRect();
  fitCanvas($("describe-overlay"), rect.width, rect.height);
  const target = round.task.target.id;
  const picked = round.answer && round.answer.object_id;
  drawOutlines($("describe-overlay"), round.task.objects, round.view, (id) => [
    id === target ? "selected" : "idle",
    id === picked ? "guess" : null,
  ]);
}

/** The client id of this description: the same again when the same words are re-sent. */
function clientIdFor(key) {
  if (!round.pending || round.pending.key !== key) round.pending = { key, clientId: uuid4() };
  return round.pending.clientId;
}

/** Send the description; on success show which object the model thinks it means. */
async function submitDescription() {
  const { task, words } = round;
  if (!task || round.busy || round.answer || words.length === 0) return;
  const key = JSON.stringify([task.environment_id, task.target.id, words]);
  const payload = { environment_id: task.environment_id, target: task.target.id, symbols: [...words], client_id: clientIdFor(key) };
  round.busy = true;
  updateWords();
  try {
    const { body } = await requestWithRetry("/api/descriptions", { method: "POST", json: payload, headers: round.hooks.headers() });
    round.answer = body.model_says || { object_id: null, probability: null };
    showFeedback();
  } catch (error) {
    if (error instanceof ApiError && (error.status === 401 || error.status === 403)) round.hooks.onAuthError();
    else round.hooks.showError(`Your description was not saved: ${error.message}`);
  } finally {
    round.busy = false;
    updateWords();
  }
}

/** The model's reading of the description, in words and on the image. */
function showFeedback() {
  const { object_id: picked, probability } = round.answer;
  let text;
  if (!picked) text = "Thank you! The model has not been trained yet, so it made no guess.";
  else {
    const percent = typeof probability === "number" ? ` (${Math.round(probability * 100)} % sure)` : "";
    text = picked === round.task.target.id
      ? `The model thinks you mean your object${percent}: it understood you.`
      : `The model thinks you mean the object outlined in dashed cyan${percent}, not yours. Other players will now try your description.`;
  }
  setText("describe-verdict", text);
  $("describe-stage").dataset.modelSays = picked || "";
  $("describe-controls").hidden = true;
  $("describe-feedback").hidden = false;
  layout();
  $("describe-next").focus();
}

/** Leave the round (after the feedback, or skipped). */
function finish() {
  if (round.busy) return;
  round.task = null;
  round.hooks.onDone();
}

/** Wire up the describe round's controls (once). */
export function initDescribeRound() {
  $("describe-submit").addEventListener("click", submitDescription);
  $("describe-skip").addEventListener("click", finish);
  $("describe-next").addEventListener("click", finish);
  new ResizeObserver(layout).observe($("describe-stage"));
}
