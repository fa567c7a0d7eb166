// Keyboard hands for the simulated rig: A pushes the left rim, D the right, W both, S
// brakes (torque against each wheel's motion). While keys are held the command is sent
// every 150 ms with a 0.25 s hold, so a lost key-up (focus change, dropped request)
// lets the push die out by itself on the engine's side within a quarter of a second.

import { api } from "./api.js";
import { live } from "./live-stream.js";

export const DRIVE_KEYS = [
  { key: "a", label: "A", action: "push left rim" },
  { key: "w", label: "W", action: "push both rims" },
  { key: "d", label: "D", action: "push right rim" },
  { key: "s", label: "S", action: "brake both" },
];
const PUSH_NM = 20;
const BRAKE_NM = 25;
const BRAKE_DEADBAND_MPS = 0.03;
const PERIOD_MS = 150;
const HOLD_S = 0.25;

/** Torques [N·m] for the held keys and the current wheel speeds. */
export function handTorques(held, speedLeftMps, speedRightMps) {
  let left = 0;
  let right = 0;
  if (held.has("w") || held.has("a")) left += PUSH_NM;
  if (held.has("w") || held.has("d")) right += PUSH_NM;
  if (held.has("s")) {
    const against = (v) => (Math.abs(v) < BRAKE_DEADBAND_MPS ? 0 : -Math.sign(v) * BRAKE_NM);
    left = against(speedLeftMps);
    right = against(speedRightMps);
  }
  return { left_nm: Math.max(-60, Math.min(60, left)), right_nm: Math.max(-60, Math.min(60, right)) };
}

/**
 * Start listening. `onChange({held, sending, error})` updates the on-screen keys.
 * Returns {setEnabled(bool), stop()}.
 */
export function startDriving(onChange) {
  const held = new Set();
  let enabled = true;
  let timer = 0;
  let inFlight = false;
  let error = "";

  const report = () => onChange({ held, sending: timer !== 0, error });

  async function send() {
    if (inFlight) return;
    const s = live.latest || {};
    const body = { ...handTorques(held, s.speed_left_mps || 0, s.speed_right_mps || 0), hold_s: HOLD_S };
    inFlight = true;
    try {
      await api("POST", "/api/rig/hand", { body });
      if (error) {
        error = "";
        report();
      }
    } catch (err) {
      error = err.message;
      if (err.status === 409 || err.status === 403 || err.status === 503) releaseAll();
      report();
    } finally {
      inFlight = false;
    }
  }

  function update() {
    if (held.size && !timer) {
      send();
      timer = setInterval(send, PERIOD_MS);
    } else if (!held.size && timer) {
      clearInterval(timer);
      timer = 0;
      // Let go at once rather than after the hold runs out.
      api("POST", "/api/rig/hand", { body: { left_nm: 0, right_nm: 0, hold_s: 0.05 } }).catch(() => {});
    } else if (held.size) {
      send();
    }
    report();
  }

  function releaseAll() {
    held.clear();
    if (timer) {
      clearInterval(timer);
      timer = 0;
    }
  }

  const typing = (el) => el && (el.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(el.tagName));

  function onDown(event) {
    if (!enabled || event.ctrlKey || event.metaKey || event.altKey || typing(event.target)) return;
    const key = event.key.toLowerCase();
    if (!DRIVE_KEYS.some((k) => k.key === key)) return;
    event.preventDefault();
    if (event.repeat || held.has(key)) return;
    held.add(key);
    update();
  }

  function onUp(event) {
    const key = event.key.toLowerCase();
    if (!held.has(key)) return;
    held.delete(key);
    update();
  }

  function onBlur() {
    if (!held.size) return;
    held.clear();
    update();
  }

  window.addEventListener("keydown", onDown);
  window.addEventListener("keyup", onUp);
  window.addEventListener("blur", onBlur);
  document.addEventListener("visibilitychange", onBlur);
  report();

  return {
    /** Press or release a key from an on-screen button (touch screens). */
    press(key, down) {
      if (!enabled) return;
      if (down) held.add(key);
      else held.delete(key);
      update();
    },
    setEnabled(on) {
      enabled = on;
      if (!on) onBlur();
      report();
    },
    stop() {
      onBlur();
      window.removeEventListener("keydown", onDown);
      window.removeEventListener("keyup", onUp);
      window.removeEventListener("blur", onBlur);
      document.removeEventListener("visibilitychange", onBlur);
    },
  };
}
