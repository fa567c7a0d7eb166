// node --test static/tests/  — the plot buffers against brute force, numbers checkable by hand.
import assert from "node:assert/strict";
import { test } from "node:test";
import { SeriesStore } from "../js/ring.js";

test("a ramp 0..999: min/max of [100, 200) is 100 and 199 at any block size", () => {
  const st = new SeriesStore(["v"], 10); // 1024 samples
  for (let i = 0; i < 1000; i++) st.push(i * 0.02, [i]);
  const out = new Float64Array(2);
  st.minMax(0, 100, 200, 1, out);
  assert.deepEqual([...out], [100, 199]); // raw scan: exact
  st.minMax(0, 100, 200, 25, out); // blocks of 16: ends snapped to 96 and 208
  assert.deepEqual([...out], [96, 207]);
});

test("after the ring wraps, the oldest partly overwritten block is not used", () => {
  const st = new SeriesStore(["v"], 8); // 256 samples
  for (let i = 0; i < 1000; i++) st.push(i, [i]);
  assert.equal(st.first, 744);
  const out = new Float64Array(2);
  st.minMax(0, st.first, st.count, 64, out);
  assert.ok(out[0] >= 744 && out[1] === 999, `${out[0]}..${out[1]}`);
});

test("pyramid answers stay inside the true range widened by one block", () => {
  const st = new SeriesStore(["v"], 12);
  const vals = [];
  for (let i = 0; i < 10000; i++) {
    vals.push(Math.sin(i / 7) * 10 + (i % 13));
    st.push(i * 0.02, [vals[i]]);
  }
  const out = new Float64Array(2);
  for (let k = 0; k < 500; k++) {
    const a = st.first + Math.floor(Math.random() * (st.length - 2));
    const b = a + 1 + Math.floor(Math.random() * (st.count - a - 1));
    const hint = Math.max(1, Math.floor((b - a) / 4));
    let block = 1;
    for (const level of st.levels) if (1 << level.shift <= hint) block = 1 << level.shift;
    st.minMax(0, a, b, hint, out);
    const lo = Math.max(st.first, a - block);
    const hi = Math.min(st.count, b + block);
    const slice = vals.slice(lo, hi);
    assert.ok(out[0] >= Math.min(...slice) && out[1] <= Math.max(...slice));
  }
});

test("lowerBound finds the first sample at or after a time", () => {
  const st = new SeriesStore(["v"], 8);
  for (let i = 0; i < 100; i++) st.push(i * 0.5, [0]);
  assert.equal(st.lowerBound(10), 20);
  assert.equal(st.lowerBound(10.1), 21);
  assert.equal(st.lowerBound(-1), 0);
  assert.equal(st.lowerBound(1e9), 100);
});

test("prepend puts older samples first and drops those not older", () => {
  const st = new SeriesStore(["v"], 10);
  for (let i = 100; i < 200; i++) st.push(i, [i]);
  st.prepend((push) => {
    for (let i = 0; i < 150; i++) push(i, [i]); // 100..149 overlap and are dropped
  });
  assert.equal(st.length, 200);
  assert.equal(st.firstT, 0);
  assert.equal(st.lastT, 199);
  assert.equal(st.at(0, 150), 150);
});
