// Small DOM helpers. Every string goes in as a text node, never as HTML:
// display names and descriptions come from the server and from other people.

/** Create an element; attrs are set as properties or attributes, strings in children become text. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (name === "class") node.className = value;
    else if (name === "dataset") Object.assign(node.dataset, value);
    else if (name.startsWith("on") && typeof value === "function") {
      node.addEventListener(name.slice(2), value);
    } else node.setAttribute(name, value === true ? "" : String(value));
  }
  append(node, children);
  return node;
}

/** Append children (nodes, strings as text, arrays flattened, null skipped). */
export function append(node, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** Replace every child of node with the given children. */
export function replaceChildren(node, ...children) {
  node.replaceChildren();
  return append(node, children);
}

/** Show exactly one of the given sections (by id), hide the others. */
export function showOnly(ids, visibleId) {
  for (const id of ids) document.getElementById(id).hidden = id !== visibleId;
}

/** Set an element's text (textContent, so it is never parsed as HTML). */
export function setText(idOrNode, text) {
  const node = typeof idOrNode === "string" ? document.getElementById(idOrNode) : idOrNode;
  node.textContent = text;
  return node;
}
