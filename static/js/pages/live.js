// The live session: which session, its controls, the rig's fault, the plots, the 3-D
// view, keyboard driving and the events. The plots draw once per animation frame from
// the ring buffers the WebSocket fills; text readouts are refreshed ten times a second.

import { get, post } from "../api.js";
import { auth } from "../auth.js";
import { patient as loadPatient, scenario as loadScenario, scenariosById, patientsById } from "../data.js";
import { fmt, h, fill, isoDay, secondsBetween, stateBadge } from "../dom.js";
import { live, onLiveEvent, store, SERIES } from "../live-stream.js";
import { PLOT_SPECS, WINDOWS_S, startPlots } from "../plots.js";
import { drivePanel, eventLog, faultPanel, mapPanel, viewerPanel } from "./live-panels.js";

const READOUT_MS = 100;
const POLL_MS = 3000;
const OPEN_STATES = new Set(["running", "paused"]);
const backfilled = new Set();

async function activeSession() {
  for (const state of ["running", "paused"]) {
    const rows = await get("/api/sessions", { state, limit: 1 });
    if (rows.length) return rows[0];
  }
  return null;
}

export async function mount(root, ctx) {
  ctx.setTitle("Live session");
  const [health, chosen] = await Promise.all([
    get("/api/health").catch(() => ({})),
    ctx.params.id ? get(`/api/sessions/${ctx.params.id}`) : activeSession(),
  ]);
  if (!ctx.alive) return;
  let session = chosen;
  const rigKind = (health.engine && health.engine.rig) || "unknown";
  const rateHz = (health.engine && health.engine.rate_hz) || 1000;

  const heading = h("h1", {}, session ? `Live session ${session.id}` : "Live");
  const sessionBox = h("section", { class: "card session-panel", id: "session-panel", "data-testid": "session-panel", "aria-labelledby": "session-title" });
  const faults = faultPanel(() => refresh());
  const windowSel = h("select", { id: "plot-window", "data-testid": "plot-window" },
    WINDOWS_S.map((s) => h("option", { value: s, selected: s === 120 }, s < 60 ? `last ${s} s` : s < 3600 ? `last ${s / 60} min` : "last hour")));
  const canvases = {};
  const readouts = [];
  const figures = PLOT_SPECS.map((spec) => {
    const canvas = h("canvas", { id: spec.id, "data-testid": spec.id, role: "img", "aria-label": `${spec.title} [${spec.unit}] over time; current values are listed above the plot.` });
    canvases[spec.id] = canvas;
    const values = spec.series.map((s, i) => {
      const v = h("span", { class: "value", id: `${spec.id}-value-${i}`, "data-testid": `${spec.id}-value-${i}` }, "–");
      readouts.push({ el: v, index: s.index, text: "" });
      return h("li", {}, h("span", { class: "swatch", style: `background:${s.color}` }), `${s.label} `, v, ` ${spec.unit}`);
    });
    return h("figure", { class: "plot card" },
      h("figcaption", {}, h("span", { class: "plot-title" }, `${spec.title} [${spec.unit}]`), h("ul", { class: "legend" }, values)),
      h("div", { class: "canvas-box" }, canvas));
  });
  const plotsSection = h("section", { class: "plots", id: "plots", "aria-labelledby": "plots-title" },
    h("div", { class: "panel-head" },
      h("h2", { id: "plots-title" }, "Live plots"),
      h("div", { class: "inline" }, h("label", { for: "plot-window" }, "Time shown"), windowSel)),
    h("div", { class: "plot-grid" }, figures));
  const viewer = viewerPanel(ctx.query);
  const drive = drivePanel(rigKind);
  const events = eventLog();
  const side = h("div", { class: "live-side" }, viewer.el, drive.el);
  root.append(
    h("div", { class: "page-head" }, heading),
    h("div", { class: "live-top" }, faults.el, sessionBox),
    h("div", { class: "live-layout" }, plotsSection, side),
    events.el);

  // ---- session details and controls -------------------------------------------------
  const controlMsg = h("p", { id: "session-control-message", "data-testid": "session-control-message", role: "status" });
  const buttons = {
    start: h("button", { type: "button", class: "primary", id: "session-start", "data-testid": "session-start" }, "Start"),
    pause: h("button", { type: "button", id: "session-pause", "data-testid": "session-pause" }, "Pause"),
    resume: h("button", { type: "button", class: "primary", id: "session-resume", "data-testid": "session-resume" }, "Resume"),
    stop: h("button", { type: "button", id: "session-stop", "data-testid": "session-stop" }, "Stop (completed)"),
    abort: h("button", { type: "button", class: "danger-outline", id: "session-abort", "data-testid": "session-abort" }, "Abort"),
  };
  const clinicState = h("span", { id: "session-state", "data-testid": "session-state" });
  const engineStateEl = h("span", { id: "engine-state", "data-testid": "engine-state", class: "badge" });
  const elapsed = h("span", { id: "session-elapsed", "data-testid": "session-elapsed" }, "–");
  const samples = h("span", { id: "session-samples", "data-testid": "session-samples" }, "–");
  let map = null;

  for (const [action, btn] of Object.entries(buttons)) {
    btn.addEventListener("click", () => control(action));
  }

  async function control(action) {
    if (!session) return;
    const path = action === "abort" ? "stop" : action;
    const body = action === "abort" ? { outcome: "aborted" } : action === "stop" ? { outcome: "completed" } : undefined;
    Object.values(buttons).forEach((b) => { b.disabled = true; });
    controlMsg.className = "";
    controlMsg.textContent = action === "start" ? "Starting: the rig homes the platform and calibrates the rollers…" : `${action}…`;
    try {
      const reply = await post(`/api/sessions/${session.id}/${path}`, body);
      if (reply.session) session = reply.session;
      controlMsg.textContent = `${reply.message} (engine ${reply.engine_state}).`;
      controlMsg.className = "ok-text";
    } catch (err) {
      controlMsg.textContent = `${action} refused: ${err.message}`;
      controlMsg.className = "error-text";
    }
    await refresh();
  }

  async function renderSession() {
    if (!session) {
      const today = new Date();
      const from = new Date(today.getFullYear(), today.getMonth(), today.getDate());
      const to = new Date(from.getTime() + 86400000);
      const upcoming = (await get("/api/sessions", { state: "scheduled", scheduled_from: from.toISOString(), scheduled_to: to.toISOString() })).slice(0, 10);
      const [people, places] = await Promise.all([patientsById(upcoming.map((s) => s.patient_id)), scenariosById()]);
      if (!ctx.alive) return;
      fill(sessionBox,
        h("h2", { id: "session-title" }, "No session is running"),
        upcoming.length
          ? [h("p", {}, "Open one of today's scheduled sessions to start it:"),
             h("ul", { class: "plain-list", "data-testid": "live-upcoming" }, upcoming.map((s) => h("li", {},
               h("a", { href: `#/live/${s.id}` }, `${fmt.time(s.scheduled_at)} — ${(people.get(s.patient_id) || {}).full_name || `patient ${s.patient_id}`}, ${(places.get(s.scenario_id) || {}).title || "scenario"}`))))]
          : h("p", {}, "Nothing else is scheduled today. ", h("a", { href: `#/schedule?date=${isoDay(today)}` }, "Open the schedule"), "."));
      return;
    }
    const [p, sc] = await Promise.all([loadPatient(session.patient_id), loadScenario(session.scenario_id)]);
    if (!ctx.alive) return;
    const chair = (p.wheelchairs || []).find((w) => w.id === session.wheelchair_id);
    fill(sessionBox,
      h("div", { class: "panel-head" },
        h("h2", { id: "session-title" }, p.full_name, h("span", { class: "muted" }, ` · ${p.identifier}`)),
        h("div", { class: "states" }, "Session ", clinicState, " · Engine ", engineStateEl)),
      h("dl", { class: "facts" },
        fact("Scenario", h("a", { href: `#/scenarios/${sc.id}` }, sc.title)),
        fact("Route", `${fmt.num(sc.length_m, 0)} m, grade ≤ ${fmt.num(sc.max_grade_pct, 1)} %, cross ≤ ${fmt.num(sc.max_cross_slope_pct, 1)} %`),
        fact("Who pushes", session.rider ? `virtual rider “${session.rider}”` : "the patient"),
        fact("Mode · controller", `${session.mode} · ${session.controller}`),
        fact("Body mass", `${fmt.num(p.body_mass_kg, 1)} kg`),
        fact("Wheelchair", chair ? `${chair.name}, ${fmt.num(chair.chair_mass_kg, 1)} kg, wheel r ${fmt.num(chair.wheel_radius_m, 3)} m` : "engine default"),
        fact("Scheduled", fmt.dateTime(session.scheduled_at)),
        fact("Elapsed / planned", [elapsed, ` / ${session.planned_duration_s ? fmt.duration(session.planned_duration_s) : "until stopped"}`]),
        fact("Samples", samples)),
      session.notes ? h("p", { class: "notes" }, session.notes) : null,
      auth.canWrite
        ? h("div", { class: "actions session-controls", role: "group", "aria-label": "Session controls" }, Object.values(buttons))
        : h("p", { class: "muted" }, "Observers watch only (E-STOP stays available)."),
      controlMsg);
    if (!map) {
      map = mapPanel(sc);
      side.prepend(map.el);
    }
    updateSession();
  }

  function updateSession() {
    if (!session) return;
    fill(clinicState, stateBadge(session.state, "session-state-badge"));
    const s = session.state;
    const e = live.latest ? live.latest.engine_state : "";
    buttons.start.disabled = s !== "scheduled";
    buttons.pause.disabled = !(s === "running" && e === "running");
    buttons.resume.disabled = !(s === "paused" || (s === "running" && (e === "idle" || e === "paused")));
    buttons.stop.disabled = !OPEN_STATES.has(s);
    buttons.abort.disabled = !OPEN_STATES.has(s);
    samples.textContent = `${session.samples.toLocaleString()}${session.lost_samples ? ` (${session.lost_samples} lost)` : ""}`;
  }

  async function refresh() {
    if (!session) return;
    try {
      session = await get(`/api/sessions/${session.id}`);
      if (ctx.alive) updateSession();
      if (OPEN_STATES.has(session.state)) backfill(session, rateHz);
    } catch {
      /* a 401 is handled centrally; otherwise try again at the next poll */
    }
  }

  // ---- live readouts, once per frame but throttled ----------------------------------
  let lastReadout = 0;
  let lastEngine = "";
  const plots = startPlots(canvases, (latest) => {
    const now = performance.now();
    if (now - lastReadout < READOUT_MS) return;
    lastReadout = now;
    faults.update(latest);
    const newest = store.count - 1;
    for (const r of readouts) {
      const text = newest >= 0 ? store.at(r.index, newest).toFixed(2) : "–";
      if (text !== r.text) {
        r.text = text;
        r.el.textContent = text;
      }
    }
    if (session) {
      const e = latest ? latest.engine_state : "offline";
      if (e !== lastEngine) {
        lastEngine = e;
        engineStateEl.textContent = e;
        engineStateEl.dataset.state = e;
        engineStateEl.className = `badge state-${e}`;
        updateSession();
      }
      elapsed.textContent = fmt.duration(secondsBetween(session.started_at, session.ended_at));
      if (map) map.update(latest, OPEN_STATES.has(session.state));
    }
  });
  viewer.followPlots(plots.frames);
  windowSel.addEventListener("change", () => plots.setWindow(Number(windowSel.value)));
  plots.setWindow(Number(windowSel.value));

  const unsubscribe = onLiveEvent((ev) => {
    if (!session || ev.session_id === session.id || ev.session_id == null) {
      events.add(ev);
      refresh();
    }
  });
  const poll = setInterval(refresh, POLL_MS);
  ctx.onCleanup(() => {
    plots.stop();
    viewer.stop();
    drive.stop();
    if (map) map.stop();
    unsubscribe();
    clearInterval(poll);
  });

  await renderSession();
  if (session) {
    get(`/api/sessions/${session.id}/events`, { limit: 1000 }).then((rows) => events.set(rows)).catch(() => {});
    if (OPEN_STATES.has(session.state)) backfill(session, rateHz);
  }
}

function fact(term, value) {
  return h("div", {}, h("dt", {}, term), h("dd", {}, value));
}

/**
 * Put the session's recorded telemetry (up to the last hour, ≤ 60 000 rows) before the
 * live samples in the plot buffers, once per session. Rows are placed on the live time
 * axis through their tick number: t = t_anchor − (seq_anchor − seq) / rate.
 */
async function backfill(session, rateHz) {
  if (backfilled.has(session.id) || !live.anchors.length || session.samples < rateHz) return;
  backfilled.add(session.id);
  const durationS = session.samples / rateHz;
  const fromS = Math.max(0, durationS - 3600);
  const every = Math.max(20, Math.ceil(((durationS - fromS) * rateHz) / 60000));
  try {
    const data = await get(`/api/sessions/${session.id}/telemetry`, { format: "json", from: fromS, every });
    const col = Object.fromEntries(data.columns.map((c, i) => [c, i]));
    const [seqA, tA] = live.anchors[live.anchors.length - 1];
    const DEG = 180 / Math.PI;
    const row = new Float64Array(SERIES.length);
    store.prepend((push) => {
      for (const r of data.rows) {
        row[0] = r[col.speed_left_mps];
        row[1] = r[col.speed_right_mps];
        row[2] = r[col.motor_left_nm];
        row[3] = r[col.motor_right_nm];
        row[4] = r[col.pitch_rad] * DEG;
        row[5] = r[col.roll_rad] * DEG;
        row[6] = 0.5 * (row[0] + row[1]);
        push(tA - (seqA - r[col.seq]) / rateHz, row);
      }
    });
  } catch {
    backfilled.delete(session.id);
  }
}
