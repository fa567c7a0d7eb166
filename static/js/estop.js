// The E-STOP: a large fixed button on every page, its global shortcut (Escape, anywhere,
// even in a text field), and a status line that says plainly whether it was sent.
// Stopping never moves the rig, so it needs no confirmation and any signed-in user,
// observers too, may press it.

import { api } from "./api.js";
import { auth } from "./auth.js";
import { engineState } from "./live-stream.js";

const REPEAT_GUARD_MS = 300;

let lastPress = 0;
let statusEl = null;
let button = null;
let signedOutHandler = () => {};

/** Install on the dock's button and status element. */
export function setupEstop(buttonEl, statusElement, onSignedOut) {
  button = buttonEl;
  statusEl = statusElement;
  signedOutHandler = onSignedOut;
  button.addEventListener("click", () => pressEstop("button"));
  window.addEventListener("keydown", onKey, { capture: true });
  setInterval(refresh, 250);
}

/**
 * Also listen for Escape inside a same-origin frame (the 3-D view). Returns a function that
 * stops listening to the frame's posted key (a same-origin frame's listener goes with it).
 */
export function watchFrameForEstop(frame) {
  const attach = () => {
    try {
      frame.contentWindow.addEventListener("keydown", onKey, { capture: true });
    } catch {
      /* cross-origin or not loaded: the button still works */
    }
  };
  frame.addEventListener("load", attach);
  // A frame from another site (the 3-D view in its own browser process) cannot be
  // listened to: its page posts the Escape key instead (ESTOP_BRIDGE in
  // app/api/routes/viewer_proxy.py). Only our frame, only from the origin it was loaded from.
  const onMessage = (event) => {
    if (event.source !== frame.contentWindow || !event.data || event.data.type !== "wheelsim-estop-key") return;
    let origin = "";
    try {
      origin = new URL(frame.src, location.href).origin;
    } catch {
      return;
    }
    if (event.origin !== origin) return;
    pressEstop("Escape key");
  };
  window.addEventListener("message", onMessage);
  return () => window.removeEventListener("message", onMessage);
}

function onKey(event) {
  if (event.key !== "Escape" || event.repeat) return;
  event.preventDefault();
  pressEstop("Escape key");
}

export async function pressEstop(how) {
  const now = Date.now();
  if (now - lastPress < REPEAT_GUARD_MS) return;
  lastPress = now;
  setStatus("sending", "E-STOP: sending…");
  if (!auth.signedIn) {
    setStatus("failed", "E-STOP NOT SENT: nobody is signed in. Use the rig's hardware stop button, then sign in.");
    return;
  }
  try {
    const reply = await api("POST", "/api/estop", { auth: false });
    setStatus("sent", `E-STOP engaged (${how}, ${new Date().toLocaleTimeString()}): engine ${reply.engine_state}. Clear it on the live page.`);
  } catch (err) {
    if (err.status === 401) {
      setStatus("failed", "E-STOP NOT SENT: your login has ended. Use the rig's hardware stop button, then sign in again.");
      signedOutHandler();
    } else if (err.status === 0) {
      setStatus("failed", "E-STOP NOT SENT: the server cannot be reached. Use the rig's hardware stop button.");
    } else {
      setStatus("failed", `E-STOP refused: ${err.message} Use the rig's hardware stop button.`);
    }
  }
}

function setStatus(kind, text) {
  statusEl.dataset.kind = kind;
  statusEl.textContent = text;
  statusEl.hidden = false;
}

function refresh() {
  const engaged = engineState() === "estop";
  button.classList.toggle("engaged", engaged);
  button.setAttribute("aria-description", engaged ? "E-STOP is engaged" : "");
  if (!engaged && statusEl.dataset.kind === "sent" && Date.now() - lastPress > 5000) {
    statusEl.hidden = true;
    statusEl.dataset.kind = "";
  }
}
