// Tables for the admin page, built from JSON rows with text nodes only.
import { el } from "./dom.js";

/** Format a value for a table cell: fractions as given digits, null as an en dash. */
export function formatValue(value, digits = 3) {
  if (value === null || value === undefined || (typeof value === "number" && Number.isNaN(value))) return "–";
  if (typeof value === "number") return Number.isInteger(value) ? String(value) : value.toFixed(digits);
  if (typeof value === "boolean") return value ? "yes" : "no";
  if (Array.isArray(value)) return value.map((item) => formatValue(item, digits)).join(", ");
  if (typeof value === "object") return JSON.stringify(value);
  return String(value);
}

/** A share in [0, 1] as a percentage with one decimal ("95.2 %"). */
export function percent(value) {
  return typeof value === "number" ? `${(value * 100).toFixed(1)} %` : "–";
}

/** Flatten nested objects into dotted keys ({"metrics": {"kl": 1}} -> {"metrics.kl": 1}). */
export function flatten(row, prefix = "", out = {}) {
  for (const [key, value] of Object.entries(row || {})) {
    const name = prefix ? `${prefix}.${key}` : key;
    if (value && typeof value === "object" && !Array.isArray(value)) flatten(value, name, out);
    else out[name] = value;
  }
  return out;
}

/**
 * A table from rows: columns is a list of {key, label, format?, numeric?};
 * without columns, every key of the (flattened) rows becomes one.
 */
export function table(rows, columns = null, { className = "", empty = "Nothing yet." } = {}) {
  const flat = rows.map((row) => flatten(row));
  const cols = columns || autoColumns(flat);
  if (!flat.length) return el("p", { class: "small" }, empty);
  const numeric = (c) => c.numeric || flat.some((row) => typeof row[c.key] === "number");
  const head = el("tr", {}, cols.map((c) => el("th", { class: numeric(c) ? "num" : null, scope: "col" }, c.label ?? c.key)));
  const body = flat.map((row) =>
    el("tr", {}, cols.map((c) => {
      const value = row[c.key];
      const text = c.format ? c.format(value, row) : formatValue(value);
      return el("td", { class: c.numeric || typeof value === "number" ? "num" : null }, text);
    })),
  );
  return el("table", { class: className }, el("thead", {}, head), el("tbody", {}, body));
}

/** One column per key that any row has, in first-seen order. */
export function autoColumns(flatRows) {
  const keys = [];
  for (const row of flatRows) for (const key of Object.keys(row)) if (!keys.includes(key)) keys.push(key);
  return keys.map((key) => ({ key, label: key.replaceAll("_", " ") }));
}
