// The live WebSocket (/api/live): one connection while signed in, on every page, so the
// header can show the engine's state and the plot buffers hold the recent past when the
// live page opens. State messages (50 Hz) go straight into the ring buffers and `latest`;
// nothing here touches the DOM — views read `latest` when they draw.

import { SeriesStore } from "./ring.js";

const DEG = 180 / Math.PI;

/** Series held for the live plots, in this order (units in the names). */
export const SERIES = [
  "speed_left_mps",
  "speed_right_mps",
  "motor_left_nm",
  "motor_right_nm",
  "pitch_deg",
  "roll_deg",
  "route_speed_mps",
];

export const store = new SeriesStore(SERIES);

export const live = {
  /** The newest {type: "state", ...} message, or null. */
  latest: null,
  /** Wall-clock time the newest state arrived [ms]. */
  latestAt: 0,
  /** "connecting" | "open" | "closed" */
  status: "closed",
  /** The newest events, oldest first (at most MAX_EVENTS). */
  events: [],
  /** Recent (seq, t_s) pairs, to place fetched telemetry on the live time axis. */
  anchors: [],
};

const MAX_EVENTS = 200;
const RECONNECT_MAX_MS = 10000;
const row = new Float64Array(SERIES.length);

let socket = null;
let wanted = false;
let retryMs = 1000;
let retryTimer = 0;
let onUnauthorized = () => {};
const eventListeners = new Set();

/** fn(event) for every {type: "event"} message. Returns an unsubscribe function. */
export function onLiveEvent(fn) {
  eventListeners.add(fn);
  return () => eventListeners.delete(fn);
}

export function onLiveUnauthorized(fn) {
  onUnauthorized = fn;
}

export function connectLive() {
  wanted = true;
  if (socket) return;
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  live.status = "connecting";
  socket = new WebSocket(`${scheme}//${location.host}/api/live`);
  socket.onopen = () => {
    live.status = "open";
    retryMs = 1000;
  };
  socket.onmessage = (ev) => handle(ev.data);
  socket.onclose = (ev) => {
    socket = null;
    live.status = "closed";
    if (ev.code === 4401) {
      wanted = false;
      onUnauthorized();
      return;
    }
    if (wanted) {
      clearTimeout(retryTimer);
      retryTimer = setTimeout(connectLive, retryMs);
      retryMs = Math.min(retryMs * 2, RECONNECT_MAX_MS);
    }
  };
}

export function disconnectLive() {
  wanted = false;
  clearTimeout(retryTimer);
  if (socket) socket.close(1000, "signed out");
  socket = null;
  live.status = "closed";
  live.latest = null;
}

function handle(text) {
  let msg;
  try {
    msg = JSON.parse(text);
  } catch {
    return;
  }
  if (msg.type === "state") {
    live.latest = msg;
    live.latestAt = Date.now();
    pushState(msg);
  } else if (msg.type === "event") {
    live.events.push(msg);
    if (live.events.length > MAX_EVENTS) live.events.splice(0, live.events.length - MAX_EVENTS);
    eventListeners.forEach((fn) => fn(msg));
  }
}

function pushState(msg) {
  const t = msg.t_s;
  if (!Number.isFinite(t)) return;
  const last = store.lastT;
  if (t <= last) {
    // A restarted engine starts its clock again: the old buffer is another run.
    if (t < last - 1) store.reset();
    else return;
  }
  row[0] = msg.speed_left_mps;
  row[1] = msg.speed_right_mps;
  row[2] = msg.motor_left_nm;
  row[3] = msg.motor_right_nm;
  row[4] = msg.pitch_rad * DEG;
  row[5] = msg.roll_rad * DEG;
  row[6] = 0.5 * (msg.speed_left_mps + msg.speed_right_mps);
  store.push(t, row);
  live.anchors.push([msg.seq, t]);
  if (live.anchors.length > 600) live.anchors.splice(0, 100);
}

/** Engine states in which a session occupies the rig. */
export const ACTIVE_ENGINE_STATES = new Set(["homing", "ready", "running", "paused"]);

export function engineState() {
  const stale = Date.now() - live.latestAt > 2000;
  if (!live.latest || stale) return live.status === "open" ? "no data" : "offline";
  return live.latest.engine_state;
}

export function engineFault() {
  return live.latest ? live.latest.fault : "";
}
