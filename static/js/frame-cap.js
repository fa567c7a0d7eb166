// A frame-rate cap for a window: the embedded 3-D view (the live page caps a same-origin
// frame; a cross-site frame caps itself and takes changes from the page). viser's client renders
// on demand, but the view follows a moving chair, so while a session runs it asks for
// every display frame; without a GPU each of those frames is rendered in software on the
// CPU the page's plots need. Capped, the window's requestAnimationFrame callbacks all run
// together in at most `hz` of the display's frames per second, with the real timestamps;
// the frames in between are skipped (nothing of the window runs in them). Everything else
// keeps the browser's semantics: ids, cancelAnimationFrame, no frames while hidden.

/**
 * Cap `win`'s animation frames at `hz` [1/s]. Idempotent per window (a reloaded frame is
 * a new window: cap it again from its `load` event). Returns a function that undoes it.
 */
export function capAnimationFrames(win, hz) {
  if (win.__wheelsimFrameCap) return win.__wheelsimFrameCap.undo;
  const realRequest = win.requestAnimationFrame;
  const realCancel = win.cancelAnimationFrame;
  checkHz(hz);
  // A display frame may come a little early (vsync jitter): allow 1/4 of a 60 Hz frame.
  let periodMs = 1000 / hz - 4;
  let waiting = new Map();
  let nextId = 1;
  let driver = 0;
  let lastRunMs = -Infinity;

  function tick(nowMs) {
    driver = 0;
    if (waiting.size === 0) return;
    if (nowMs - lastRunMs < periodMs) {
      driver = realRequest.call(win, tick);
      return;
    }
    lastRunMs = nowMs;
    const batch = waiting; // callbacks asked for during the batch wait for the next frame
    waiting = new Map();
    for (const callback of batch.values()) {
      try {
        callback(nowMs);
      } catch (err) {
        if (typeof win.reportError === "function") win.reportError(err);
        else win.setTimeout(() => { throw err; }, 0);
      }
    }
  }

  const cap = {
    hz,
    /** A new cap [1/s], from the next display frame on. */
    setHz(next) {
      checkHz(next);
      cap.hz = next;
      periodMs = 1000 / next - 4;
    },
    request(callback) {
      const id = nextId++;
      waiting.set(id, callback);
      if (!driver) driver = realRequest.call(win, tick);
      return id;
    },
    cancel(id) {
      waiting.delete(id);
    },
    undo() {
      if (win.__wheelsimFrameCap !== cap) return;
      if (driver) realCancel.call(win, driver);
      win.requestAnimationFrame = realRequest;
      win.cancelAnimationFrame = realCancel;
      delete win.__wheelsimFrameCap;
      for (const callback of waiting.values()) realRequest.call(win, callback);
      waiting = new Map();
    },
  };
  win.requestAnimationFrame = cap.request;
  win.cancelAnimationFrame = cap.cancel;
  win.__wheelsimFrameCap = cap;
  return cap.undo;
}

/** The caps a window accepts [1/s]: a frame every 10 s up to a 240 Hz display's every frame. */
export const MIN_CAP_HZ = 0.1;
export const MAX_CAP_HZ = 240;

function checkHz(hz) {
  if (!(typeof hz === "number" && hz >= MIN_CAP_HZ && hz <= MAX_CAP_HZ)) {
    throw new RangeError(`a frame cap must be ${MIN_CAP_HZ} to ${MAX_CAP_HZ} Hz, got ${hz}`);
  }
}

/** What the live page posts to a cross-site view's frame to change its cap. */
export const CAP_MESSAGE = "wheelsim-view-cap";

/**
 * In the view's own frame (another site): take cap changes from the page that embeds it,
 * `{type: CAP_MESSAGE, hz}` posted by `win.parent` only; anything else, or a cap out of
 * range, is ignored. Returns a function that stops listening.
 */
export function acceptCapFromParent(win) {
  const onMessage = (event) => {
    const cap = win.__wheelsimFrameCap;
    const data = event.data;
    if (!cap || event.source !== win.parent || !data || data.type !== CAP_MESSAGE) return;
    try {
      cap.setHz(data.hz);
    } catch {
      /* out of range: keep the cap it has */
    }
  };
  win.addEventListener("message", onMessage);
  return () => win.removeEventListener("message", onMessage);
}

/**
 * "The plots first": how often a software-rendered 3-D view may draw, from how smoothly the
 * live page's plots run. Without a GPU each frame the view draws is rasterized on the CPU,
 * in the browser's one GPU process that also composites the page, so on a busy machine the
 * view's frames come out of the plots' (measured 2026-12-21 with a process spinning on one
 * of two cores: a view held at 4 Hz left the plots 22–33 frames a second, with whole seconds
 * of none; held at 1 Hz, 55). Fed the plots' frames of each whole second, it halves the view's cap (down to
 * `minHz`) after a second under `lowFps` (or 3/4 of the best second seen, on a slower
 * display), and doubles it (up to `maxHz`) after `recoverS` seconds in a row at 90 % of the
 * best second (and 5 above the low mark). A raise the plots could not afford — a drop
 * within `2 × recoverS` seconds of it — doubles the wait before the next raise, up to
 * `maxRecoverS`, so a machine that stays busy does not see-saw. A second the page was
 * hidden (no frames by design) is not fed.
 */
export class ViewCapGovernor {
  constructor({ maxHz = 4, minHz = 0.5, lowFps = 40, recoverS = 5, maxRecoverS = 80 } = {}) {
    checkHz(maxHz);
    checkHz(minHz);
    if (minHz > maxHz) throw new RangeError(`minHz ${minHz} is above maxHz ${maxHz}`);
    Object.assign(this, { maxHz, minHz, lowFps, recoverS, maxRecoverS });
    this.hz = maxHz;
    this.lowestHz = maxHz;
    this.changes = 0;
    this.bestFps = 0;
    this.calmS = 0;
    this.waitS = recoverS; // smooth seconds in a row before the next raise
    this.sinceRaiseS = Infinity;
  }

  /** One whole second with `fps` plot frames; returns the view's cap [1/s] from now. */
  update(fps) {
    this.bestFps = Math.max(this.bestFps, fps);
    this.sinceRaiseS += 1;
    const low = Math.min(this.lowFps, 0.75 * this.bestFps);
    const smooth = Math.max(low + 5, 0.9 * this.bestFps);
    const before = this.hz;
    if (fps < low) {
      this.calmS = 0;
      this.hz = Math.max(this.minHz, this.hz / 2);
      if (this.hz !== before && this.sinceRaiseS <= 2 * this.recoverS) {
        this.waitS = Math.min(this.maxRecoverS, 2 * this.waitS);
      }
    } else if (fps >= smooth) {
      this.calmS += 1;
      if (this.calmS >= this.waitS && this.hz < this.maxHz) {
        this.calmS = 0;
        this.sinceRaiseS = 0;
        this.hz = Math.min(this.maxHz, this.hz * 2);
      }
    } else {
      this.calmS = 0;
    }
    if (this.hz !== before) this.changes += 1;
    this.lowestHz = Math.min(this.lowestHz, this.hz);
    return this.hz;
  }
}

/**
 * The name of the browser's WebGL renderer, probed once on a throwaway context (the same
 * backend the 3-D view's frame gets), or "" where there is no WebGL.
 */
export function webglRenderer(doc = document) {
  try {
    const gl = doc.createElement("canvas").getContext("webgl");
    if (!gl) return "";
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    const lose = gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
    return name;
  } catch {
    return "";
  }
}

/** Whether a renderer name is a CPU rasterizer (SwiftShader, llvmpipe, softpipe, …). */
export function isSoftwareRenderer(name) {
  return /swiftshader|llvmpipe|softpipe|software/i.test(name);
}

/**
 * The 3-D view's resolution where WebGL is software: three quarters of its CSS pixels,
 * viser's own floor. viser lowers its resolution by itself only when it sees runs of
 * frames under 0.5 s apart; a software view that draws fewer than two frames a second never
 * gets there and stays at full size, which keeps it that slow (README, *Dashboard*).
 */
export const SOFTWARE_VIEW_DPR = 0.75;

/**
 * The view's address with viser's `fixedDpr` set to `dpr` (its client reads it from its
 * page's query); `url` as given when `dpr` is 0 or it already names one.
 */
export function withFixedDpr(url, dpr, base = "http://localhost/") {
  if (!dpr) return url;
  const u = new URL(url, base);
  if (u.searchParams.has("fixedDpr")) return url;
  u.searchParams.set("fixedDpr", String(dpr));
  return /^[a-z]+:/i.test(url) ? u.href : u.pathname + u.search + u.hash;
}
