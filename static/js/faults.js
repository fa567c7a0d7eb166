// What each fault code means for the clinician, and what the rig does about it
// (engine/safety_limits.py: FaultCode and SAFE_ACTIONS; docs/safety.md).

const HOLD = "The rollers have no torque and the platform is held where it is.";
const LEVEL = "The rollers have no torque; the platform is held, then brought back level.";

export const FAULTS = {
  estop_command: ["E-STOP pressed on a screen", "Nothing moves until the E-STOP is cleared. The platform is held where it is, never levelled."],
  estop_input: ["Hardware E-STOP pressed", "Release the hardware E-STOP button first; until then clearing is refused. The platform is held."],
  torque_limit: ["Roller torque over the limit", LEVEL],
  speed_limit: ["Wheel speed over the limit", LEVEL],
  accel_limit: ["Acceleration over the limit", LEVEL],
  tilt_limit: ["Platform tilt over 10°", LEVEL],
  tilt_rate_limit: ["Platform tilting too fast", HOLD],
  actuator_travel: ["Platform actuator out of travel", HOLD],
  encoder_stale: ["Wheel encoder stopped reporting", LEVEL],
  encoder_jump: ["Wheel encoder jumped", LEVEL],
  non_finite: ["A non-numeric value in the loop", HOLD],
  driver_fault: ["The rig's motor driver reported a fault", HOLD],
  driver_heartbeat_lost: ["The rig's driver stopped answering", HOLD],
  app_heartbeat_lost: ["The clinic app stopped answering the engine", "The rollers braked to a controlled stop; the platform is held, then levelled."],
  deadline_overrun: ["The control loop missed its deadlines", LEVEL],
  instability: ["The rollers started to oscillate", LEVEL],
  limit_switch: ["A limit switch was hit", HOLD],
  link_lost: ["The link to the rig was lost", HOLD],
  calibration_failed: ["The rollers' calibration failed", "The rollers have no torque and the platform has not moved. Clear, then arm again to repeat the calibration."],
  homing_failed: ["The platform did not find its zero position", HOLD],
};

/** [title, what the rig does] for a fault code (or the engine state when no code). */
export function describeFault(code, engineState) {
  if (code && FAULTS[code]) return FAULTS[code];
  if (engineState === "estop") return FAULTS.estop_command;
  return [code ? `Fault: ${code}` : "Fault", HOLD];
}

export const CLEAR_STEPS = [
  "Check the patient first: are they safe, and do they want to go on?",
  "Remove the cause (release a hardware E-STOP; check the chair sits on the rollers).",
  "Confirm below and clear. The cause must have been gone for half a second, or the rig refuses and says why.",
  "After clearing, the engine is idle: Resume re-homes and calibrates the rig and goes on; Stop ends the session (aborted).",
];
