// node --test static/tests/  — keyboard hands: which torque for which keys.
import assert from "node:assert/strict";
import { test } from "node:test";

globalThis.window = { addEventListener() {} };
globalThis.document = { addEventListener() {}, visibilityState: "visible" };
const { handTorques } = await import("../js/drive.js");

test("A pushes the left rim, D the right, W both (20 N·m)", () => {
  assert.deepEqual(handTorques(new Set(["a"]), 0, 0), { left_nm: 20, right_nm: 0 });
  assert.deepEqual(handTorques(new Set(["d"]), 0, 0), { left_nm: 0, right_nm: 20 });
  assert.deepEqual(handTorques(new Set(["w"]), 0, 0), { left_nm: 20, right_nm: 20 });
  assert.deepEqual(handTorques(new Set(["a", "d"]), 0, 0), { left_nm: 20, right_nm: 20 });
});

test("S brakes each wheel against its own motion (25 N·m), nothing below 0.03 m/s", () => {
  assert.deepEqual(handTorques(new Set(["s"]), 1.0, -0.5), { left_nm: -25, right_nm: 25 });
  const slow = handTorques(new Set(["s", "w"]), 0.01, 0.5);
  assert.equal(Math.abs(slow.left_nm), 0);
  assert.equal(slow.right_nm, -25);
});
