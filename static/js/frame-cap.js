// A frame-rate cap for a same-origin window: the embedded 3-D view. viser's client renders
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
  // A display frame may come a little early (vsync jitter): allow 1/4 of a 60 Hz frame.
  const periodMs = 1000 / hz - 4;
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
