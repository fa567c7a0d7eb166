// Who is signed in, and the idle logoff.
//
// The server ends a login unused for `idle_logoff_s` (15 min). The live page polls, and
// polling alone would keep a forgotten screen signed in, so the client keeps its own
// clock of *user* activity (keys, pointer, touch) and signs out when it runs out. While
// the user is active but sends no request (reading, filling a long form) it touches
// GET /api/me once a minute so the server's clock agrees. One exception, on purpose:
// while the rig is running a session and this tab is visible, the dashboard stays signed
// in — an E-STOP refused with 401 mid-session would be worse than a screen that stays on.

import { api, lastRequestAt, setCsrfToken } from "./api.js";

const ACTIVITY_EVENTS = ["keydown", "pointerdown", "pointermove", "wheel", "touchstart"];
const KEEPALIVE_S = 60;
const CHECK_PERIOD_MS = 5000;

export const auth = {
  user: null,
  idleLogoffS: 900,
  get signedIn() {
    return this.user !== null;
  },
  get canWrite() {
    return this.user !== null && this.user.role !== "observer";
  },
};

let lastActivityAt = Date.now();
let timer = 0;
let idleExempt = () => false;
let onIdle = () => {};
const listeners = new Set();

function markActive() {
  lastActivityAt = Date.now();
}

function accept(reply) {
  auth.user = reply.user;
  auth.idleLogoffS = reply.idle_logoff_s || 900;
  setCsrfToken(reply.csrf_token);
  markActive();
  startIdleClock();
  listeners.forEach((fn) => fn(auth));
}

/** Subscribe to sign-in / sign-out changes. */
export function onAuthChange(fn) {
  listeners.add(fn);
}

/** fn() → true while idle logoff must not happen (a session is running, tab visible). */
export function setIdleExemption(fn) {
  idleExempt = fn;
}

/** fn(message) is called when the idle clock signs the user out. */
export function onIdleLogoff(fn) {
  onIdle = fn;
}

/** Resume an existing login (cookie) → true, or false when signed out. */
export async function restore() {
  try {
    accept(await api("GET", "/api/me", { auth: false }));
    return true;
  } catch (err) {
    if (err.status === 401) return false;
    throw err;
  }
}

export async function login(username, password) {
  accept(await api("POST", "/api/auth/login", { body: { username, password }, auth: false }));
}

/** Sign out on the server (best effort) and forget the user here. */
export async function logout() {
  if (auth.user) {
    try {
      await api("POST", "/api/auth/logout", { auth: false });
    } catch {
      /* already signed out on the server */
    }
  }
  forget();
}

/** Forget the user without asking the server (after a 401). */
export function forget() {
  const was = auth.user;
  auth.user = null;
  setCsrfToken(null);
  clearInterval(timer);
  timer = 0;
  if (was) listeners.forEach((fn) => fn(auth));
}

function startIdleClock() {
  clearInterval(timer);
  timer = setInterval(checkIdle, CHECK_PERIOD_MS);
}

async function checkIdle() {
  if (!auth.user) return;
  const now = Date.now();
  const exempt = idleExempt() && document.visibilityState === "visible";
  if (exempt) markActive();
  const idleS = (now - lastActivityAt) / 1000;
  if (idleS > auth.idleLogoffS) {
    await logout();
    onIdle(`Signed out after ${Math.round(auth.idleLogoffS / 60)} minutes without activity. Sign in again to continue.`);
    return;
  }
  const sinceRequestS = (now - lastRequestAt) / 1000;
  if (idleS < KEEPALIVE_S && sinceRequestS > KEEPALIVE_S) {
    try {
      await api("GET", "/api/me");
    } catch {
      /* a 401 is handled by api(); a network error is retried next time */
    }
  }
}

for (const type of ACTIVITY_EVENTS) {
  window.addEventListener(type, markActive, { passive: true, capture: true });
}
