// The live page's plots: one animation-frame loop draws every plot (never one draw per
// message), canvases are sized by a ResizeObserver (no layout reads per frame), and
// window.wheelsimPlotStats / window.wheelsimLoadHistory serve the benchmark.

import { SERIES, store, live } from "./live-stream.js";
import { TimePlot } from "./plot.js";

const LEFT = "#0b5cad"; // blue
const RIGHT = "#b34700"; // dark orange: differs from the blue in hue and lightness
const ROUTE = "#1b7a3a"; // green

const I = Object.fromEntries(SERIES.map((n, i) => [n, i]));

/** The plots of the live page: ids, titles, units, series (legend labels). */
export const PLOT_SPECS = [
  {
    id: "plot-wheel-speed",
    title: "Wheel speed",
    unit: "m/s",
    minSpan: 0.5,
    series: [
      { index: I.speed_left_mps, label: "left", color: LEFT },
      { index: I.speed_right_mps, label: "right", color: RIGHT },
    ],
  },
  {
    id: "plot-roller-torque",
    title: "Roller torque",
    unit: "N·m",
    minSpan: 2,
    series: [
      { index: I.motor_left_nm, label: "left", color: LEFT },
      { index: I.motor_right_nm, label: "right", color: RIGHT },
    ],
  },
  {
    id: "plot-pitch-roll",
    title: "Pitch and roll",
    unit: "°",
    minSpan: 2,
    series: [
      { index: I.pitch_deg, label: "pitch", color: LEFT },
      { index: I.roll_deg, label: "roll", color: RIGHT },
    ],
  },
  {
    id: "plot-route-speed",
    title: "Speed along the route",
    unit: "m/s",
    minSpan: 0.5,
    series: [{ index: I.route_speed_mps, label: "mean of wheels", color: ROUTE, width: 2 }],
  },
];

export const WINDOWS_S = [30, 120, 600, 3600];

const stats = { frames: 0, lastFrameMs: 0, points: 0, drawnPoints: 0, fps: 0, windowS: 120 };
window.wheelsimPlotStats = stats;

/**
 * Mount the plots on their canvases. `onFrame(latest)` runs in the same animation frame
 * (text readouts). Returns {setWindow(s), stop()}.
 */
export function startPlots(canvases, onFrame) {
  const plots = PLOT_SPECS.map((spec) => {
    const canvas = canvases[spec.id];
    return new TimePlot(canvas, store, { series: spec.series, minSpan: spec.minSpan });
  });
  const observer = new ResizeObserver((entries) => {
    const dpr = window.devicePixelRatio || 1;
    for (const entry of entries) {
      const plot = plots.find((p) => p.canvas === entry.target);
      const box = entry.contentRect;
      if (plot) plot.resize(box.width, box.height, dpr);
    }
  });
  plots.forEach((p) => observer.observe(p.canvas));
  let raf = 0;
  let fpsFrames = 0;
  let fpsSince = performance.now();

  function frame(now) {
    raf = requestAnimationFrame(frame);
    const started = performance.now();
    const tEnd = store.lastT;
    let drawn = 0;
    for (const plot of plots) {
      if (plot.cols > 0 && plot.cssHeight > 1) drawn += plot.draw(tEnd, stats.windowS);
    }
    onFrame(live.latest);
    stats.frames += 1;
    stats.lastFrameMs = performance.now() - started;
    stats.points = store.length;
    stats.drawnPoints = drawn;
    fpsFrames += 1;
    if (now - fpsSince >= 1000) {
      stats.fps = (fpsFrames * 1000) / (now - fpsSince);
      fpsFrames = 0;
      fpsSince = now;
    }
  }
  raf = requestAnimationFrame(frame);
  return {
    /** Frames drawn since the page loaded. */
    frames: () => stats.frames,
    setWindow(seconds) {
      stats.windowS = seconds;
    },
    stop() {
      cancelAnimationFrame(raf);
      observer.disconnect();
    },
  };
}

/**
 * Fill the plot buffers with `seconds` of synthetic history at 50 Hz, placed before what
 * they hold (so live data keeps arriving after it). For the benchmark: returns the
 * number of samples now held.
 */
export function loadSyntheticHistory(seconds) {
  const n = Math.max(0, Math.min(Math.floor(seconds * 50), store.capacity));
  const end = store.length ? store.firstT : live.latest ? live.latest.t_s : 0;
  const start = end - n / 50;
  const row = new Float64Array(SERIES.length);
  store.prepend((push) => {
    for (let j = 0; j < n; j++) {
      const t = start + j / 50;
      const push1 = Math.max(0, Math.sin(2 * Math.PI * t)) ** 2;
      const drift = 0.1 * Math.sin(t / 37);
      const noise = () => (Math.random() - 0.5) * 0.02;
      row[0] = 1.05 + 0.12 * push1 + drift + noise();
      row[1] = 1.02 + 0.12 * push1 - drift + noise();
      row[2] = 3 * push1 - 1 + noise();
      row[3] = 3 * push1 - 1.2 + noise();
      row[4] = 2.9 * Math.sin(t / 23) + noise();
      row[5] = 1.1 * Math.sin(t / 41) + noise();
      row[6] = 0.5 * (row[0] + row[1]);
      push(t, row);
    }
  });
  return store.length;
}

window.wheelsimLoadHistory = (seconds) => loadSyntheticHistory(Number(seconds) || 0);
