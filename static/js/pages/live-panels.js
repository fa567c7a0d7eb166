// The live page's side panels: the fault panel, keyboard driving, the 3-D view frame,
// the route map with the chair on it, and the event log. Each returns its element and an
// update function the page calls (throttled) from its animation frame.

import { api } from "../api.js";
import { auth } from "../auth.js";
import { fmt, h, fill } from "../dom.js";
import { DRIVE_KEYS, startDriving } from "../drive.js";
import { watchFrameForEstop } from "../estop.js";
import { CAP_MESSAGE, SOFTWARE_VIEW_DPR, ViewCapGovernor, capAnimationFrames, isSoftwareRenderer, webglRenderer, withFixedDpr } from "../frame-cap.js";
import { CLEAR_STEPS, describeFault } from "../faults.js";
import { drawMarker, drawScenario } from "../scenario-map.js";

// ---- fault panel --------------------------------------------------------------------

export function faultPanel(onCleared) {
  const title = h("h2", { id: "fault-title", "data-testid": "fault-title" }, "Rig: no fault");
  const what = h("p", { id: "fault-what", "data-testid": "fault-what" });
  // The engine's own words for what it saw (the telemetry carries the code only).
  const seen = h("p", { id: "fault-seen", "data-testid": "fault-seen", class: "muted", hidden: true });
  const confirm = h("input", { type: "checkbox", id: "fault-confirm", "data-testid": "fault-confirm" });
  const clearBtn = h("button", { type: "button", class: "primary", id: "fault-clear", "data-testid": "fault-clear", disabled: true }, "Clear fault");
  const result = h("p", { id: "fault-clear-result", "data-testid": "fault-clear-result", role: "alert", hidden: true });
  const detail = h("div", { class: "fault-detail", hidden: true },
    h("div", {}, what, seen, h("ol", { class: "steps" }, CLEAR_STEPS.map((s) => h("li", {}, s)))),
    h("div", { class: "stack-tight" },
      auth.canWrite
        ? [h("label", { for: "fault-confirm", class: "checkbox" }, confirm, " I have checked the patient and the rig, and the cause is gone."),
           h("div", { class: "actions" }, clearBtn)]
        : h("p", { class: "muted" }, "Clearing a fault needs a clinician (your role is observer).")));
  const el = h("section", { class: "card fault-panel", id: "fault-panel", "data-testid": "fault-panel", "data-state": "ok", "aria-labelledby": "fault-title" }, title, detail, result);
  confirm.addEventListener("change", () => { clearBtn.disabled = !confirm.checked; });
  clearBtn.addEventListener("click", async () => {
    clearBtn.disabled = true;
    result.hidden = false;
    result.className = "";
    result.textContent = "Clearing…";
    try {
      const reply = await api("POST", "/api/faults/clear");
      result.textContent = `Cleared: the engine is ${reply.engine_state}. Resume re-homes and calibrates; Stop ends the session.`;
      result.className = "ok-text";
      confirm.checked = false;
      onCleared();
    } catch (err) {
      result.textContent = err.status === 409 ? `Not cleared: ${err.message}` : `Not cleared: ${err.message}`;
      result.className = "error-text";
      clearBtn.disabled = !confirm.checked;
    }
  });
  let last = "";
  return {
    el,
    update(latest) {
      const state = latest ? latest.engine_state : "";
      const fault = latest ? latest.fault : "";
      const active = state === "fault" || state === "estop";
      const key = `${active}|${state}|${fault}`;
      if (key === last) return;
      last = key;
      el.dataset.state = active ? "fault" : "ok";
      el.classList.toggle("alarm", active);
      detail.hidden = !active;
      if (active) {
        if (result.className === "ok-text") result.hidden = true;
        const [name, does] = describeFault(fault, state);
        title.textContent = `${state === "estop" ? "E-STOP" : "Fault"}: ${name}${fault ? ` (${fault})` : ""}`;
        what.textContent = does;
        seen.hidden = true;
        // The engine publishes the detail with its status, up to 10 ticks after the
        // telemetry showed the fault: ask again a few times while it is still empty.
        const ask = (triesLeft) => api("GET", "/api/health").then((health) => {
          const said = health && health.engine ? health.engine.fault_detail : "";
          if (last !== key) return;
          if (said) {
            seen.textContent = `What the rig saw: ${said}`;
            seen.hidden = false;
          } else if (triesLeft > 0) {
            setTimeout(() => ask(triesLeft - 1), 300);
          }
        }).catch(() => {});
        ask(3);
      } else {
        title.textContent = "Rig: no fault";
        // Keep "Cleared" in view until the rig runs again; an old refusal goes at once.
        if (result.className !== "ok-text" || state === "running") result.hidden = true;
      }
    },
  };
}

// ---- keyboard driving ---------------------------------------------------------------

export function drivePanel(rigKind) {
  const status = h("p", { id: "drive-status", "data-testid": "drive-status", class: "muted", role: "status" });
  const caps = new Map();
  const enable = h("input", { type: "checkbox", id: "drive-enable", "data-testid": "drive-enable", checked: rigKind === "sim" });
  const keys = h("div", { class: "keys", role: "group", "aria-label": "Hand-rim keys" },
    DRIVE_KEYS.map((k) => {
      const cap = h("button", { type: "button", class: `keycap key-${k.key}`, "data-testid": `drive-key-${k.key}`, "aria-pressed": "false", "aria-label": `${k.label}: ${k.action}` },
        h("kbd", {}, k.label), h("span", {}, k.action));
      caps.set(k.key, cap);
      return cap;
    }));
  const el = h("section", { class: "card drive-panel", id: "drive-panel", "data-testid": "drive-panel", "aria-labelledby": "drive-title" },
    h("h2", { id: "drive-title" }, "Keyboard driving (simulated rig)"),
    rigKind === "sim"
      ? h("p", { class: "muted" }, "Hold a key to push the hand rims: the sim rig only, at most 20 N·m, each push lasting 0.25 s unless repeated. Keys work anywhere on this page except in a text field.")
      : h("p", { class: "muted" }, `The rig is “${rigKind || "unknown"}”: keyboard hands drive the simulated rig only.`),
    h("label", { class: "checkbox", for: "drive-enable" }, enable, " Keyboard driving on"),
    keys, status);
  const driver = startDriving(({ held, sending, error }) => {
    for (const [key, cap] of caps) {
      const down = held.has(key);
      cap.classList.toggle("down", down);
      cap.setAttribute("aria-pressed", String(down));
    }
    status.textContent = error ? `Refused: ${error}` : sending ? `Pushing: ${[...held].map((k) => k.toUpperCase()).join(" + ")}` : enable.checked ? "Ready." : "Off.";
    status.className = error ? "error-text" : "muted";
  });
  driver.setEnabled(enable.checked && auth.canWrite);
  enable.disabled = rigKind !== "sim" || !auth.canWrite;
  enable.addEventListener("change", () => driver.setEnabled(enable.checked));
  for (const [key, cap] of caps) {
    cap.disabled = rigKind !== "sim" || !auth.canWrite;
    cap.addEventListener("pointerdown", (e) => { e.preventDefault(); cap.setPointerCapture(e.pointerId); driver.press(key, true); });
    cap.addEventListener("pointerup", () => driver.press(key, false));
    cap.addEventListener("pointercancel", () => driver.press(key, false));
    cap.addEventListener("keydown", (e) => { if (e.key === " " || e.key === "Enter") { e.preventDefault(); if (!e.repeat) driver.press(key, true); } });
    cap.addEventListener("keyup", (e) => { if (e.key === " " || e.key === "Enter") driver.press(key, false); });
    cap.addEventListener("blur", () => driver.press(key, false));
  }
  return { el, stop: () => driver.stop() };
}

// ---- 3-D view -----------------------------------------------------------------------

const VIEWER_PREF = "wheelsim.viewer";
/**
 * The embedded view's frame-rate cap [1/s] where WebGL is rendered on the CPU (no usable
 * GPU). Each frame the view renders then holds the page's main thread for 0.1–0.15 s: the
 * compositor reads the frame's pixels back and waits for the software rasterizer, which
 * runs on one thread of the GPU process. Measured (`wheelsim bench dashboard`, 2 cores,
 * 2026-12-13, same-origin): uncapped the view managed ~5 frames a second and the plots as
 * many; capped at 4 Hz the plots drew 21 a second. It is the cap the view starts at: the
 * governor (ViewCapGovernor) lowers it while the plots suffer. With a GPU the view is
 * uncapped, and the full-screen tab is always viser's own.
 */
export const SOFTWARE_VIEW_HZ = 4;
const EMBED_RECHECK_MS = 30_000;
const GOVERN_MS = 1000;

/**
 * The 3-D view, embedded from the address GET /api/viewer/embed gives: by default from the
 * other loopback name (127.0.0.1 ↔ localhost), so the frame is another site and Chromium
 * renders it in its own process, off the plots' main thread. When it is same-origin
 * (viewer_origin = same, or no twin name) it shares that thread: without a GPU it then
 * draws at most SOFTWARE_VIEW_HZ frames a second (viser itself stops drawing while the
 * frame is scrolled out of sight or the tab is hidden). It can be switched off (remembered
 * on this device, or `?viewer=off` in the page's address).
 */
export function viewerPanel(query) {
  const wanted = query.get("viewer") ? query.get("viewer") !== "off" : localStorage.getItem(VIEWER_PREF) !== "off";
  const frame = h("iframe", { src: "about:blank", id: "viewer-frame", "data-testid": "viewer-frame", title: "3-D view of the rig and the route" });
  const note = h("p", { class: "viewer-note", id: "viewer-note", hidden: true, role: "status" });
  const toggle = h("input", { type: "checkbox", id: "viewer-toggle", "data-testid": "viewer-toggle", checked: wanted });
  const unwatchEstop = watchFrameForEstop(frame);
  const renderer = webglRenderer();
  const software = isSoftwareRenderer(renderer);
  const capHz = software ? SOFTWARE_VIEW_HZ : 0;
  // Software WebGL: viser draws at a fixed three quarters of the frame's CSS pixels.
  const address = (url) => withFixedDpr(url, software ? SOFTWARE_VIEW_DPR : 0, location.href);
  // The cap the view draws at: SOFTWARE_VIEW_HZ, then what the governor decides.
  const governor = capHz ? new ViewCapGovernor({ maxHz: capHz }) : null;
  const box = h("div", { id: "viewer", "data-testid": "viewer", class: "viewer", "data-webgl-renderer": renderer }, frame, note);
  // What the governor asks for, for the bench and a curious clinician's dev tools.
  const publishCap = (changedMs) => Object.assign(box.dataset, {
    frameCapHz: String(governor ? governor.hz : 0),
    ...(governor && { frameCapLowestHz: String(governor.lowestHz), frameCapChanges: String(governor.changes) }),
    ...(changedMs !== undefined && { frameCapChangedMs: String(Math.round(changedMs)) }),
  });
  publishCap();
  const applyCap = () => {
    if (!governor || frame.getAttribute("src") === "about:blank") return;
    const hz = governor.hz;
    let same = null;
    try {
      same = frame.contentWindow.__wheelsimFrameCap ? frame.contentWindow : null;
    } catch {
      /* another site: it caps itself (the proxy's script) and takes our messages */
    }
    if (same) same.__wheelsimFrameCap.setHz(hz);
    else if (frame.contentWindow) frame.contentWindow.postMessage({ type: CAP_MESSAGE, hz }, new URL(frame.src).origin);
  };
  frame.addEventListener("load", () => {
    if (!capHz || frame.getAttribute("src") === "about:blank") return;
    try {
      capAnimationFrames(frame.contentWindow, governor.hz);
    } catch {
      /* not same-origin: nothing of the frame's runs on our thread */
    }
    applyCap(); // a cross-site frame starts at SOFTWARE_VIEW_HZ: tell it where we are
  });
  // The plots first (ViewCapGovernor): fed the plots' frames of each second the page shows.
  let govern = 0;
  const followPlots = (plotFrames) => {
    if (!governor) return;
    let frames0 = plotFrames();
    let since = performance.now();
    govern = setInterval(() => {
      const now = performance.now();
      const frames = plotFrames();
      const seconds = (now - since) / 1000;
      const fps = (frames - frames0) / seconds;
      frames0 = frames;
      since = now;
      if (document.hidden || !toggle.checked || seconds > 2.5) return; // asleep, not slow
      const before = governor.hz;
      if (governor.update(fps) === before) return;
      publishCap(now);
      applyCap();
    }, GOVERN_MS);
  };
  const el = h("section", { class: "card viewer-panel", "aria-labelledby": "viewer-title" },
    h("div", { class: "panel-head" },
      h("h2", { id: "viewer-title" }, "3-D view"),
      h("a", { href: "/viewer/", target: "_blank", rel: "noopener", id: "viewer-fullscreen", "data-testid": "viewer-fullscreen" }, "Full screen (new tab)")),
    h("label", { class: "checkbox viewer-toggle", for: "viewer-toggle" }, toggle, " Show the 3-D view here"),
    box);
  // Asked again every EMBED_RECHECK_MS: after a restart of the app the old ticket is dead
  // (its key is drawn at start-up) while this page's login lives on; a new address reloads
  // the frame. The same login and key give the same address: no reload.
  const embed = () => api("GET", "/api/viewer/embed").then((reply) => {
    if (!toggle.checked) return;
    box.dataset.crossSite = String(reply.cross_site);
    const url = address(reply.url);
    if (frame.getAttribute("src") !== url) frame.src = url;
  }).catch(() => {
    if (toggle.checked && frame.getAttribute("src") === "about:blank") frame.src = address("/viewer/");
  });
  const recheck = setInterval(() => {
    if (toggle.checked) embed();
  }, EMBED_RECHECK_MS);
  const show = (on) => {
    if (!on) {
      frame.setAttribute("src", "about:blank");
      note.textContent = "The 3-D view is switched off on this page.";
      note.hidden = false;
      return;
    }
    note.hidden = true;
    // From another site when the server says so (its own browser process: without a GPU a
    // same-origin frame's WebGL is composited on this page's thread and starves the plots).
    embed();
    fetch("/viewer/", { credentials: "same-origin" }).then((r) => {
      if (!r.ok) {
        note.textContent = `The 3-D view is not available yet (/viewer/ answers ${r.status}).`;
        note.hidden = false;
      }
    }).catch(() => {});
  };
  toggle.addEventListener("change", () => {
    localStorage.setItem(VIEWER_PREF, toggle.checked ? "on" : "off");
    show(toggle.checked);
  });
  show(wanted);
  const stop = () => {
    clearInterval(govern);
    clearInterval(recheck);
    unwatchEstop();
  };
  return { el, followPlots, stop };
}

// ---- route map ----------------------------------------------------------------------

export function mapPanel(scenario) {
  const canvas = h("canvas", { id: "live-map", "data-testid": "live-map", class: "map small", role: "img", "aria-label": `Route of ${scenario.title}, with the chair's position` });
  const el = h("section", { class: "card map-panel", "aria-labelledby": "map-title" },
    h("h2", { id: "map-title" }, `Route: ${scenario.title}`), canvas);
  const base = document.createElement("canvas");
  let view = null;
  const redrawBase = () => {
    view = drawScenario(base, scenario, { width: canvas.clientWidth, height: canvas.clientHeight });
    canvas.width = base.width;
    canvas.height = base.height;
  };
  const observer = new ResizeObserver(redrawBase);
  observer.observe(canvas);
  return {
    el,
    update(latest, showChair) {
      if (!view || !canvas.width) return;
      const ctx = canvas.getContext("2d");
      ctx.setTransform(1, 0, 0, 1, 0, 0);
      ctx.drawImage(base, 0, 0);
      if (showChair && latest) {
        const dpr = canvas.width / Math.max(1, canvas.clientWidth);
        ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
        drawMarker(ctx, view, latest.x_m, latest.y_m, latest.heading_rad);
      }
    },
    stop: () => observer.disconnect(),
  };
}

// ---- event log ----------------------------------------------------------------------

const MAX_SHOWN = 40;

export function eventLog() {
  const list = h("ol", { id: "event-log", "data-testid": "event-log", class: "events", reversed: true });
  const el = h("section", { class: "card events-panel", "aria-labelledby": "events-title", role: "log" },
    h("h2", { id: "events-title" }, "Events"), list);
  const items = [];
  const render = () => fill(list, items.length ? items.slice(-MAX_SHOWN).reverse().map(item) : h("li", { class: "muted" }, "No events yet."));
  render();
  return {
    el,
    set(events) {
      items.splice(0, items.length, ...events);
      render();
    },
    add(event) {
      items.push(event);
      render();
    },
  };
}

function item(ev) {
  const when = ev.at ? fmt.time(ev.at) : fmt.time(new Date().toISOString());
  return h("li", { class: `event kind-${ev.kind}` },
    h("span", { class: "when" }, when), " ",
    h("span", { class: "kind" }, ev.kind), " ",
    h("span", {}, ev.message),
    Number.isFinite(ev.t_s) ? h("span", { class: "muted" }, ` (t = ${fmt.duration(ev.t_s)})`) : null);
}
