// The demo page: embed the live 3D view (viser) from port 8080 of this host, or say it is not running.
import { setText } from "./dom.js";

const DEFAULT_PORT = 8080;
const PROBE_TIMEOUT_MS = 3000;

/** A valid TCP port number, or null. */
function validPort(value) {
  const port = Number(value);
  return value !== null && value !== "" && Number.isInteger(port) && port >= 1 && port <= 65535 ? port : null;
}

/**
 * The demo's port: ?port=N on this page's URL, else the server's (a "demo_port" field in
 * GET /health, if the server sends one), else 8080.
 */
export function demoPort(search = window.location.search, serverPort = null) {
  return validPort(new URLSearchParams(search).get("port")) ?? validPort(serverPort) ?? DEFAULT_PORT;
}

/** The demo port the server announces in /health, or null. */
async function serverDemoPort() {
  try {
    const response = await fetch("/health", { cache: "no-store" });
    return response.ok ? ((await response.json()).demo_port ?? null) : null;
  } catch {
    return null;
  }
}

/** The live view's URL: same protocol and host as this page, the demo's port. */
export function viewerUrl(location, port) {
  return `${location.protocol}//${location.hostname}:${port}/`;
}

/** Whether anything answers at url (an opaque no-cors request only fails when nothing listens). */
async function reachable(url) {
  const controller = new AbortController();
  const timer = setTimeout(() => controller.abort(), PROBE_TIMEOUT_MS);
  try {
    await fetch(url, { mode: "no-cors", cache: "no-store", signal: controller.signal });
    return true;
  } catch {
    return false;
  } finally {
    clearTimeout(timer);
  }
}

/** Show the view if the demo is running, else a note on how to start it. */
async function init() {
  const port = demoPort(window.location.search, await serverDemoPort());
  const url = viewerUrl(window.location, port);
  setText("demo-port", String(port));
  const link = document.getElementById("viewer-link");
  link.href = url;
  setText(link, url);
  const note = document.getElementById("viewer-note");
  const viewer = document.getElementById("viewer");
  document.body.dataset.viewer = "probing";
  if (await reachable(url)) {
    viewer.src = url;
    viewer.hidden = false;
    document.body.dataset.viewer = "embedded";
    return;
  }
  setText(note, `The live 3D view is not reachable at ${url}. It runs when the demo is started `
    + "alongside the game server (see the README); reload this page once it is up.");
  note.hidden = false;
  document.body.dataset.viewer = "unreachable";
}

init();
