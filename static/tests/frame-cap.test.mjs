// node --test static/tests/  — the 3-D view's frame-rate cap, on a fake 60 Hz display.
import assert from "node:assert/strict";
import { test } from "node:test";

import { capAnimationFrames, isSoftwareRenderer } from "../js/frame-cap.js";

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
