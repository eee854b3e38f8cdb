// The cross-validation table in the layout of the paper's Table I: environment rows
// in columns of ten, then the category rows (γ) and the average in the last column.
import { el } from "./dom.js";
import { percent } from "./tables.js";

const ROWS_PER_COLUMN = 10;
const NAME_KEYS = ["held_out", "name", "label", "environment_id", "environment", "category", "id"];

/** The first of the given keys that the object has (not null), or undefined. */
function pick(object, keys) {
  for (const key of keys) if (object && object[key] !== undefined && object[key] !== null) return object[key];
  return undefined;
}

/** One result row as {name, tLklh, kl}, from any of the spellings the JSON may use. */
function normaliseRow(row, fallbackName = "") {
  return {
    name: String(pick(row, NAME_KEYS) ?? fallbackName),
    tLklh: pick(row, ["t_lklh", "tlklh", "t_likelihood"]),
    kl: pick(row, ["kl", "KL", "kl_loss", "mean_kl"]),
    paperTLklh: pick(row, ["paper_t_lklh"]),
    paperKl: pick(row, ["paper_kl"]),
  };
}

/** Which part of the table a row belongs to: "environment", "category" or "average". */
function rowKind(row) {
  const kind = String(pick(row, ["split", "kind", "type", "level", "group"]) ?? "").toLowerCase();
  if (kind.startsWith("env")) return "environment";
  if (kind.startsWith("cat")) return "category";
  if (["average", "avg", "mean", "all", "overall", "total"].includes(kind)) return "average";
  const name = String(pick(row, ["held_out", "name", "label", "id"]) ?? "").toLowerCase();
  if (["average", "avg", "mean", "all", "overall"].includes(name)) return "average";
  return /^e\d/.test(name) ? "environment" : "category";
}

/** A list of rows from an array, or from an object keyed by name. */
function rowsOf(value) {
  if (Array.isArray(value)) return value;
  if (value && typeof value === "object") return Object.entries(value).map(([name, row]) => ({ name, ...row }));
  return [];
}

/**
 * Sort the cross-validation JSON into {environments, categories, average}.
 * Accepts a list of rows with a split/kind field, or an object with
 * environments / categories / average parts (each a list or an object keyed by name).
 */
export function normaliseCv(data) {
  const result = { environments: [], categories: [], average: null };
  if (!data) return result;
  if (!Array.isArray(data) && typeof data === "object") {
    const envs = pick(data, ["environments", "environment", "by_environment", "leave_one_environment_out"]);
    const cats = pick(data, ["categories", "category", "by_category", "leave_one_category_out"]);
    const average = pick(data, ["average", "avg", "mean", "overall"]);
    if (envs || cats || average) {
      result.environments = rowsOf(envs).map((row) => normaliseRow(row));
      result.categories = rowsOf(cats).map((row) => normaliseRow(row));
      if (average && typeof average === "object") result.average = normaliseRow(average, "average");
      return result;
    }
    data = pick(data, ["rows", "table"]) ?? [];
  }
  for (const row of rowsOf(data)) {
    const kind = rowKind(row);
    if (kind === "average") result.average = normaliseRow(row, "average");
    else (kind === "environment" ? result.environments : result.categories).push(normaliseRow(row));
  }
  return result;
}

/** Display name of a category row: "γ3" for "3" or "category 3". */
function categoryName(name) {
  const digits = name.match(/\d+/);
  return digits ? `γ${digits[0]}` : name;
}

/** Cells of one result (name, t_lklh, KL); gaps are empty cells. */
function resultCells(result, first) {
  const sep = first ? null : "sep";
  if (!result) return [el("td", { class: sep }), el("td"), el("td")];
  const twoDigits = (value) => (typeof value === "number" ? value.toFixed(2) : "–");
  // the paper's figure for the same row, where there is one, in small type below ours
  const paper = (value, format) =>
    typeof value === "number"
      ? [el("br"), el("small", { class: "paper", title: "the paper's Table I" }, `paper ${format(value)}`)]
      : [];
  return [
    el("th", { scope: "row", class: sep }, result.name),
    el("td", { class: "num" }, percent(result.tLklh), paper(result.paperTLklh, percent)),
    el("td", { class: "num" }, twoDigits(result.kl), paper(result.paperKl, twoDigits)),
  ];
}

/** The columns of the table: lists of results (null = a gap row). */
export function cvColumns({ environments, categories, average }) {
  const columns = [];
  for (let i = 0; i < environments.length; i += ROWS_PER_COLUMN) columns.push(environments.slice(i, i + ROWS_PER_COLUMN));
  let last = columns.length && columns.at(-1).length < ROWS_PER_COLUMN ? columns.pop() : [];
  const tail = [...categories.map((c) => ({ ...c, name: categoryName(c.name) }))];
  if (average) tail.push(null, { ...average, name: "average" });
  if (tail.length) last = last.length ? [...last, null, ...tail] : tail;
  if (last.length) columns.push(last);
  return columns;
}

/** The Table I element, or null when the data holds no recognisable rows. */
export function cvTable(data) {
  const parts = normaliseCv(data);
  const columns = cvColumns(parts);
  if (!columns.length) return null;
  const height = Math.max(...columns.map((c) => c.length));
  const head = el("tr", {}, columns.map((_, i) => [
    el("th", { class: i ? "sep" : null, scope: "col" }),
    el("th", { class: "num", scope: "col" }, "t_lklh"),
    el("th", { class: "num", scope: "col" }, "KL"),
  ]));
  const body = [];
  for (let r = 0; r < height; r += 1) {
    const cells = columns.map((column, i) => resultCells(column[r] ?? null, i === 0));
    const isGap = columns.every((column) => !column[r]);
    body.push(el("tr", { class: isGap ? "gap" : null }, cells));
  }
  return el("table", { class: "cv" }, el("thead", {}, head), el("tbody", {}, body));
}
