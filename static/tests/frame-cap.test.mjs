// node --test static/tests/  — the 3-D view's frame-rate cap, on a fake 60 Hz display.
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  CAP_MESSAGE,
  ViewCapGovernor,
  acceptCapFromParent,
  capAnimationFrames,
  isSoftwareRenderer,
  withFixedDpr,
} from "../js/frame-cap.js";

/** A window whose display frames come when `frame(t)` is called. */
function fakeWindow() {
  let pending = new Map();
  let next = 1;
  const win = {
    requestAnimationFrame(cb) {
      pending.set(next, cb);
      return next++;
    },
    cancelAnimationFrame(id) {
      pending.delete(id);
    },
    errors: [],
    reportError(err) {
      win.errors.push(err);
    },
    frame(t) {
      const due = pending;
      pending = new Map();
      for (const cb of due.values()) cb(t);
    },
    get pendingCount() {
      return pending.size;
    },
  };
  return win;
}

/** Display frames at 60 Hz for `seconds`, with a loop that asks for every frame. */
function runLoop(win, seconds) {
  const ran = [];
  const loop = (t) => {
    ran.push(t);
    win.requestAnimationFrame(loop);
  };
  win.requestAnimationFrame(loop);
  for (let i = 1; i <= 60 * seconds; i++) win.frame((i * 1000) / 60);
  return ran;
}

test("uncapped, a loop runs in all 60 frames of a second", () => {
  assert.equal(runLoop(fakeWindow(), 1).length, 60);
});

test("capped at 20 Hz, it runs in every third frame of a 60 Hz display, real timestamps", () => {
  const win = fakeWindow();
  capAnimationFrames(win, 20);
  const ran = runLoop(win, 1);
  assert.equal(ran.length, 20);
  assert.equal(ran[1] - ran[0], 50); // 3 frames of 1000/60 ms
});

test("capped at 30 Hz: every second frame", () => {
  const win = fakeWindow();
  capAnimationFrames(win, 30);
  assert.equal(runLoop(win, 1).length, 30);
});

test("callbacks asked for in one frame run together; cancel works; nothing runs when idle", () => {
  const win = fakeWindow();
  capAnimationFrames(win, 20);
  const seen = [];
  win.requestAnimationFrame((t) => seen.push(["a", t]));
  const b = win.requestAnimationFrame((t) => seen.push(["b", t]));
  win.requestAnimationFrame((t) => seen.push(["c", t]));
  win.cancelAnimationFrame(b);
  win.frame(100);
  assert.deepEqual(seen, [["a", 100], ["c", 100]]);
  assert.equal(win.pendingCount, 0); // no callback waiting: the cap asks for no frame
});

test("a throwing callback is reported and the others still run", () => {
  const win = fakeWindow();
  capAnimationFrames(win, 20);
  let ran = false;
  win.requestAnimationFrame(() => {
    throw new Error("boom");
  });
  win.requestAnimationFrame(() => {
    ran = true;
  });
  win.frame(16);
  assert.equal(ran, true);
  assert.equal(win.errors.length, 1);
});

test("capping twice keeps one cap; undo restores the window's own functions", () => {
  const win = fakeWindow();
  const own = win.requestAnimationFrame;
  const undo = capAnimationFrames(win, 20);
  assert.equal(capAnimationFrames(win, 10), undo);
  undo();
  assert.equal(win.requestAnimationFrame, own);
  assert.equal(runLoop(win, 1).length, 60);
});

test("software rasterizers are told from GPUs by the renderer's name", () => {
  const swiftshader = "ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero) (0x0000C0DE)), SwiftShader driver)";
  assert.equal(isSoftwareRenderer(swiftshader), true);
  assert.equal(isSoftwareRenderer("llvmpipe (LLVM 15.0.6, 256 bits)"), true);
  assert.equal(isSoftwareRenderer("ANGLE (Intel, Mesa Intel(R) UHD Graphics 620 (KBL GT2), OpenGL 4.6)"), false);
  assert.equal(isSoftwareRenderer(""), false); // no WebGL: nothing to cap
});

test("withFixedDpr adds viser's fixedDpr to an absolute or a path address, once", () => {
  assert.equal(
    withFixedDpr("http://localhost:8000/viewer/t/abc/", 0.75),
    "http://localhost:8000/viewer/t/abc/?fixedDpr=0.75",
  );
  assert.equal(withFixedDpr("/viewer/", 0.75), "/viewer/?fixedDpr=0.75");
  assert.equal(withFixedDpr("/viewer/?a=1", 0.5), "/viewer/?a=1&fixedDpr=0.5");
  assert.equal(withFixedDpr("/viewer/?fixedDpr=2", 0.75), "/viewer/?fixedDpr=2");
  assert.equal(withFixedDpr("/viewer/", 0), "/viewer/");
});

test("setHz changes the cap from the next frame; a cap out of range is refused", () => {
  const win = fakeWindow();
  capAnimationFrames(win, 20);
  assert.equal(runLoop(win, 1).length, 20);
  win.__wheelsimFrameCap.setHz(2);
  const ran = [];
  const loop = (t) => {
    ran.push(t);
    win.requestAnimationFrame(loop);
  };
  win.requestAnimationFrame(loop);
  for (let i = 61; i <= 180; i++) win.frame((i * 1000) / 60); // two more seconds
  assert.equal(ran.length, 4); // 2 Hz × 2 s
  assert.throws(() => win.__wheelsimFrameCap.setHz(0), RangeError);
  assert.throws(() => win.__wheelsimFrameCap.setHz(Number.NaN), RangeError);
  assert.throws(() => capAnimationFrames(fakeWindow(), 1000), RangeError);
  assert.equal(win.__wheelsimFrameCap.hz, 2);
});

test("acceptCapFromParent: only the parent's cap messages, in range, change the cap", () => {
  const listeners = [];
  const parent = {};
  const win = fakeWindow();
  win.parent = parent;
  win.addEventListener = (type, fn) => listeners.push([type, fn]);
  win.removeEventListener = (type, fn) => {
    const i = listeners.findIndex(([t, f]) => t === type && f === fn);
    if (i >= 0) listeners.splice(i, 1);
  };
  capAnimationFrames(win, 4);
  const stop = acceptCapFromParent(win);
  const post = (source, data) => listeners.forEach(([, fn]) => fn({ source, data }));
  post(parent, { type: CAP_MESSAGE, hz: 1 });
  assert.equal(win.__wheelsimFrameCap.hz, 1);
  post({}, { type: CAP_MESSAGE, hz: 2 }); // another window
  post(parent, { type: "other", hz: 2 });
  post(parent, { type: CAP_MESSAGE, hz: "2" }); // not a number
  post(parent, { type: CAP_MESSAGE, hz: 0 });
  post(parent, null);
  assert.equal(win.__wheelsimFrameCap.hz, 1);
  stop();
  post(parent, { type: CAP_MESSAGE, hz: 2 });
  assert.equal(win.__wheelsimFrameCap.hz, 1);
});

test("ViewCapGovernor halves the view's cap each second the plots are under 40 fps", () => {
  const g = new ViewCapGovernor({ maxHz: 4, minHz: 0.5 });
  assert.equal(g.update(60), 4);
  assert.deepEqual([33, 25, 0, 12].map((fps) => g.update(fps)), [2, 1, 0.5, 0.5]);
  assert.equal(g.lowestHz, 0.5);
  assert.equal(g.changes, 3);
});

test("ViewCapGovernor doubles it back after 5 smooth seconds in a row (90 % of the best)", () => {
  const g = new ViewCapGovernor({ maxHz: 4, minHz: 0.5 });
  g.update(60);
  g.update(20); // 2 Hz
  g.update(20); // 1 Hz
  // 54 = 90 % of 60 counts as smooth, 50 does not and restarts the count.
  assert.deepEqual([54, 54, 54, 54, 50].map((fps) => g.update(fps)), [1, 1, 1, 1, 1]);
  assert.deepEqual([55, 55, 55, 55, 55].map((fps) => g.update(fps)), [1, 1, 1, 1, 2]);
  assert.deepEqual(Array(5).fill(60).map((fps) => g.update(fps)), [2, 2, 2, 2, 4]);
  assert.deepEqual(Array(10).fill(60).map((fps) => g.update(fps)), Array(10).fill(4)); // at maxHz
  assert.equal(g.changes, 4);
});

test("ViewCapGovernor on a 30 Hz display: low means under 22.5 (3/4 of 30), smooth 27.5 (5 above)", () => {
  const g = new ViewCapGovernor({ maxHz: 4 });
  assert.deepEqual(Array(10).fill(30).map((fps) => g.update(fps)), Array(10).fill(4));
  assert.deepEqual([22, 23, 26].map((fps) => g.update(fps)), [2, 2, 2]);
  assert.deepEqual([27, 28, 28, 28, 28, 28].map((fps) => g.update(fps)), [2, 2, 2, 2, 2, 4]);
  assert.throws(() => new ViewCapGovernor({ maxHz: 1, minHz: 2 }), RangeError);
});

test("ViewCapGovernor: a raise the plots cannot afford doubles the wait for the next (≤ 80 s)", () => {
  const g = new ViewCapGovernor({ maxHz: 4, minHz: 0.5 });
  g.update(60);
  g.update(20); // 2 Hz
  const smooth = (n) => Array(n).fill(60).map((fps) => g.update(fps));
  assert.equal(smooth(5).at(-1), 4); // raised after 5 s
  assert.equal(g.update(20), 2); // dropped 1 s after the raise: the next wait is 10 s
  assert.equal(g.waitS, 10);
  assert.equal(smooth(9).at(-1), 2);
  assert.equal(g.update(60), 4); // the 10th smooth second
  for (let i = 0; i < 11; i++) g.update(60); // survived 11 s (> 2 × 5): no backoff
  assert.equal(g.update(20), 2);
  assert.equal(g.waitS, 10);
  for (const expected of [20, 40, 80, 80]) {
    smooth(g.waitS); // raised
    g.update(20); // and dropped at once
    assert.equal(g.waitS, expected);
  }
});
