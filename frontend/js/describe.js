// The describe round: the player describes the highlighted object with lexicon words (chips),
// optionally one relation word and the other block's words after it ("red next to blue"),
// and sees which object the model thinks the description means. Server strings go in as text.
import { ApiError, requestWithRetry } from "./api.js";
import { el, replaceChildren, setText } from "./dom.js";
import { viewBox } from "./geometry.js";
import { drawOutlines, fitCanvas } from "./outlines.js";
import { uuid4 } from "./uuid.js";
import { clickWord, isPressed, lexiconCount, nextStep, partsOf, removeAt, wordLabel } from "./words.js";

export const MAX_WORDS = 4; // lexicon words; a relation word comes on top

const $ = (id) => document.getElementById(id);

const round = {
  task: null,
  words: [], // the words in the order they were built (the landmark's after the relation)
  relations: [], // the relation words the serving model knows (none for a plain model)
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
  const relations = Array.isArray(task.relations) ? task.relations : [];
  Object.assign(round, { task, relations, words: [], imageReady: false, busy: false, answer: null, pending: null });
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
  showChips(task.lexicon, relations);
  $("describe-feedback").hidden = true;
  $("describe-controls").hidden = false;
  updateWords();
}

/** A toggle button for a word; it shows the word as people read it ("next to"). */
function chipFor(word, className) {
  const attrs = { type: "button", class: className, "aria-pressed": "false", dataset: { word }, onclick: () => toggleWord(word) };
  return el("button", attrs, wordLabel(word));
}

/** The lexicon's words as chips, and its relation words as a group of their own (if any). */
function showChips(lexicon, relations) {
  replaceChildren($("describe-chips"), lexicon.map((word) => chipFor(word, "chip")));
  replaceChildren($("describe-relations"), relations.map((word) => chipFor(word, "chip relation")));
  $("describe-relation-group").hidden = relations.length === 0;
}

/** A click on a chip: the word joins the part being built, or leaves it (words.js rules). */
function toggleWord(word) {
  if (round.busy || round.answer) return;
  round.hooks.clearError();
  const { words, refused } = clickWord(round.words, word, round.relations, MAX_WORDS);
  round.words = words;
  if (refused) round.hooks.showNotice(refused, 3000);
  updateWords();
}

/** A click on a word of the preview removes it. */
function removeWord(index) {
  if (round.busy || round.answer) return;
  round.hooks.clearError();
  round.words = removeAt(round.words, index, round.relations);
  updateWords();
}

/** The description built so far as a sentence of removable words. */
function showSentence() {
  const { words, relations } = round;
  if (!words.length) return replaceChildren($("describe-words"), "(click words below)");
  const frozen = round.busy || Boolean(round.answer);
  const tokens = words.map((word, index) => {
    const label = wordLabel(word);
    const attrs = { type: "button", class: relations.includes(word) ? "token relation" : "token", disabled: frozen, "aria-label": `remove “${label}”`, dataset: { word }, onclick: () => removeWord(index) };
    return el("button", attrs, label);
  });
  replaceChildren($("describe-words"), tokens.flatMap((token, i) => (i ? [" ", token] : [token])));
}

/** Show the description built so far and which chips are pressed. */
function updateWords() {
  const { words, relations } = round;
  showSentence();
  const parts = partsOf(words, relations);
  const stage = $("describe-stage");
  stage.dataset.words = words.join(" ");
  stage.dataset.relation = parts.relation || "";
  stage.dataset.landmark = parts.landmark.join(" ");
  setText("describe-hint", nextStep(words, relations));
  const frozen = round.busy || Boolean(round.answer);
  const full = lexiconCount(words, relations) >= MAX_WORDS;
  for (const chip of [...$("describe-chips").children, ...$("describe-relations").children]) {
    const word = chip.dataset.word;
    const on = isPressed(words, word, relations);
    const isRelation = relations.includes(word);
    chip.setAttribute("aria-pressed", String(on));
    // a referent word while the landmark is being built: in the sentence, not in this part
    chip.classList.toggle("used", !on && !isRelation && words.includes(word));
    chip.disabled = frozen || (!on && (isRelation ? Boolean(parts.relation) : full));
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
