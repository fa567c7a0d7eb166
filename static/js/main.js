// The dashboard's shell: hash routing, the header (who is signed in, the engine's state),
// the E-STOP dock, and what happens on a 401 anywhere (back to the login page, saying why).

import { onUnauthorized } from "./api.js";
import { auth, forget, logout, onAuthChange, onIdleLogoff, restore, setIdleExemption } from "./auth.js";
import { h, fill } from "./dom.js";
import { setupEstop } from "./estop.js";
import { ACTIVE_ENGINE_STATES, connectLive, disconnectLive, engineFault, engineState, live, onLiveUnauthorized } from "./live-stream.js";
import "./plots.js"; // installs window.wheelsimLoadHistory / wheelsimPlotStats at load
import * as history from "./pages/history.js";
import * as liveSession from "./pages/live.js";
import * as loginPage from "./pages/login.js";
import * as patients from "./pages/patients.js";
import * as scenarios from "./pages/scenarios.js";
import * as schedule from "./pages/schedule.js";

const ROUTES = [
  { path: /^\/login$/, page: loginPage.mount, public: true },
  { path: /^\/patients$/, page: patients.mountList, nav: "patients" },
  { path: /^\/patients\/(new|\d+)$/, page: patients.mountEdit, keys: ["id"], nav: "patients" },
  { path: /^\/scenarios$/, page: scenarios.mount, nav: "scenarios" },
  { path: /^\/scenarios\/new$/, page: scenarios.mountUpload, nav: "scenarios" },
  { path: /^\/scenarios\/(\d+)$/, page: scenarios.mount, keys: ["id"], nav: "scenarios" },
  { path: /^\/schedule$/, page: schedule.mount, nav: "schedule" },
  { path: /^\/schedule\/new$/, page: schedule.mountNew, nav: "schedule" },
  { path: /^\/live$/, page: liveSession.mount, nav: "live" },
  { path: /^\/live\/(\d+)$/, page: liveSession.mount, keys: ["id"], nav: "live" },
  { path: /^\/history$/, page: history.mount, nav: "history" },
  { path: /^\/history\/(\d+)$/, page: history.mount, keys: ["patientId"], nav: "history" },
];
const DEFAULT_ROUTE = "#/schedule";

const mainEl = document.getElementById("main");
let current = null; // {cleanups: [], alive: bool}
let loginMessage = "";

export function navigate(hash) {
  if (location.hash === hash) route();
  else location.hash = hash;
}

function parseHash() {
  const raw = location.hash.replace(/^#/, "") || "/";
  const [path, qs = ""] = raw.split("?");
  return { path, query: new URLSearchParams(qs) };
}

async function route() {
  const { path, query } = parseHash();
  const match = ROUTES.map((r) => ({ r, m: r.path.exec(path) })).find((x) => x.m);
  if (!match) {
    location.replace(auth.signedIn ? DEFAULT_ROUTE : "#/login");
    return;
  }
  const { r, m } = match;
  if (!r.public && !auth.signedIn) {
    location.replace(`#/login?next=${encodeURIComponent(location.hash)}`);
    return;
  }
  if (r.public && auth.signedIn) {
    location.replace(query.get("next") || DEFAULT_ROUTE);
    return;
  }
  if (current) {
    current.alive = false;
    current.cleanups.forEach((fn) => fn());
  }
  const ctx = {
    params: Object.fromEntries((r.keys || []).map((k, i) => [k, m[i + 1]])),
    query,
    navigate,
    alive: true,
    cleanups: [],
    onCleanup(fn) {
      if (ctx.alive) ctx.cleanups.push(fn);
      else fn();
    },
    setTitle(text) {
      document.title = `${text} — WheelSim`;
    },
    takeLoginMessage() {
      const msg = loginMessage;
      loginMessage = "";
      return msg;
    },
  };
  current = ctx;
  updateNav(r.nav);
  const container = h("div", { class: "page" });
  fill(mainEl, container);
  try {
    await r.page(container, ctx);
  } catch (err) {
    if (!ctx.alive || err.status === 401 || err.name === "AbortError") return;
    container.append(h("p", { class: "error-box", role: "alert" }, `This page could not be loaded: ${err.message}`));
  }
  if (ctx.alive) {
    const heading = container.querySelector("h1");
    if (heading && !container.contains(document.activeElement)) {
      heading.tabIndex = -1;
      heading.focus({ preventScroll: true });
    }
  }
}

// ---- header -------------------------------------------------------------------------

function updateNav(active) {
  for (const link of document.querySelectorAll("#main-nav a")) {
    if (link.dataset.nav === active) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
}

function renderUser() {
  const box = document.getElementById("user-box");
  const nav = document.getElementById("main-nav");
  const signedIn = auth.signedIn;
  box.hidden = !signedIn;
  nav.hidden = !signedIn;
  document.getElementById("rig-status").hidden = !signedIn;
  if (signedIn) {
    document.getElementById("user-name").textContent = auth.user.display_name || auth.user.username;
    document.getElementById("user-role").textContent = auth.user.role;
  }
}

function renderRigStatus() {
  const el = document.getElementById("rig-status");
  if (el.hidden) return;
  const state = engineState();
  const fault = engineFault();
  const alarm = state === "fault" || state === "estop";
  const text = alarm ? `Engine: ${state}${fault ? ` (${fault})` : ""}` : `Engine: ${state}`;
  const link = el.querySelector("a");
  if (link.textContent !== text) link.textContent = text;
  el.dataset.state = state;
  el.classList.toggle("alarm", alarm);
  el.classList.toggle("active", ACTIVE_ENGINE_STATES.has(state));
  el.title = `Live stream: ${live.status}`;
}

// ---- sign-in state ------------------------------------------------------------------

function signedOut(message) {
  if (!auth.signedIn && parseHash().path === "/login") return;
  forget();
  disconnectLive();
  loginMessage = message;
  const next = parseHash().path === "/login" ? "" : `?next=${encodeURIComponent(location.hash)}`;
  navigate(`#/login${next}`);
}

const ENDED = "Your login has ended (signed out elsewhere, or 15 minutes without activity). Sign in again.";

onUnauthorized(() => signedOut(ENDED));
onLiveUnauthorized(() => signedOut(ENDED));
onIdleLogoff((message) => signedOut(message));
setIdleExemption(() => ACTIVE_ENGINE_STATES.has(engineState()));
onAuthChange(() => {
  renderUser();
  if (auth.signedIn) connectLive();
  else disconnectLive();
});

document.getElementById("logout-button").addEventListener("click", async () => {
  await logout();
  disconnectLive();
  loginMessage = "You are signed out.";
  navigate("#/login");
});

document.getElementById("skip-link").addEventListener("click", (event) => {
  event.preventDefault();
  mainEl.focus();
});

setupEstop(document.getElementById("estop-button"), document.getElementById("estop-status"), () => signedOut(ENDED));
setInterval(renderRigStatus, 250);
window.addEventListener("hashchange", route);

(async () => {
  try {
    await restore();
  } catch (err) {
    loginMessage = `The server cannot be reached: ${err.message}`;
  }
  renderUser();
  route();
})();
