// One time-series plot on a canvas, drawn from a SeriesStore. At most two vertices per
// pixel column: when a column holds more than two samples it is drawn as its min–max
// envelope (from the store's pyramid), otherwise the samples themselves are joined.
// The y range follows the data: it grows at once and shrinks only when the data use less
// than half of it, so the axis does not twitch with every push.

const MARGIN = { left: 52, right: 10, top: 8, bottom: 22 };
const FONT = "12px system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif";
const AXIS_TEXT = "#2b2f33";
const GRID = "#d5dae0";
const ZERO = "#8a939c";
const TIME_STEPS_S = [0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200];
const LINE_GAP_S = 0.5; // samples further apart than this are not joined

export class TimePlot {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {import("./ring.js").SeriesStore} store
   * @param {{series: {index: number, color: string, width?: number}[], minSpan: number}} opts
   *   minSpan: the smallest y range shown [series unit], so noise is not magnified
   */
  constructor(canvas, store, { series, minSpan }) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d", { alpha: false });
    this.store = store;
    this.series = series;
    this.minSpan = minSpan;
    this.cssWidth = 0;
    this.cssHeight = 0;
    this.dpr = 1;
    this.lo = NaN;
    this.hi = NaN;
    this.cols = 0;
    this.bounds = new Float64Array(0);
    this.colMin = [];
    this.colMax = [];
    this.pair = new Float64Array(2);
  }

  /** Size the backing store to the element's box (call on resize, not per frame). */
  resize(cssWidth, cssHeight, dpr) {
    this.cssWidth = Math.max(1, Math.floor(cssWidth));
    this.cssHeight = Math.max(1, Math.floor(cssHeight));
    this.dpr = dpr;
    this.canvas.width = Math.round(this.cssWidth * dpr);
    this.canvas.height = Math.round(this.cssHeight * dpr);
    const cols = Math.max(1, this.cssWidth - MARGIN.left - MARGIN.right);
    if (cols !== this.cols) {
      this.cols = cols;
      this.bounds = new Float64Array(cols + 1);
      this.colMin = this.series.map(() => new Float64Array(cols));
      this.colMax = this.series.map(() => new Float64Array(cols));
    }
  }

  /** Draw the window (tEnd − span, tEnd] [s]; returns the number of vertices drawn. */
  draw(tEnd, span) {
    const { ctx, store, cols } = this;
    const w = cols;
    const h = Math.max(1, this.cssHeight - MARGIN.top - MARGIN.bottom);
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, this.cssWidth, this.cssHeight);
    ctx.font = FONT;
    if (!Number.isFinite(tEnd) || store.length === 0) {
      this.drawAxes(0, span, -1, 1, w, h);
      ctx.fillStyle = AXIS_TEXT;
      ctx.textAlign = "center";
      ctx.fillText("waiting for data", MARGIN.left + w / 2, MARGIN.top + h / 2);
      return 0;
    }
    const t0 = tEnd - span;
    const bounds = this.bounds;
    const dt = span / w;
    for (let c = 0; c <= w; c++) bounds[c] = store.lowerBound(t0 + c * dt);
    const samples = bounds[w] - bounds[0];
    const envelope = samples > 2 * w;
    // Pass 1: the y range of what is visible.
    let lo = Infinity;
    let hi = -Infinity;
    if (envelope) {
      const hint = Math.max(1, Math.floor(samples / w / 4));
      for (let s = 0; s < this.series.length; s++) {
        const idx = this.series[s].index;
        const mins = this.colMin[s];
        const maxs = this.colMax[s];
        for (let c = 0; c < w; c++) {
          store.minMax(idx, bounds[c], bounds[c + 1], hint, this.pair);
          mins[c] = this.pair[0];
          maxs[c] = this.pair[1];
          if (this.pair[0] < lo) lo = this.pair[0];
          if (this.pair[1] > hi) hi = this.pair[1];
        }
      }
    } else {
      const a = Math.max(store.first, bounds[0] - 1);
      for (const { index } of this.series) {
        for (let i = a; i < bounds[w]; i++) {
          const v = store.at(index, i);
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
    }
    this.updateRange(lo, hi);
    const yLo = this.lo;
    const yHi = this.hi;
    this.drawAxes(t0, span, yLo, yHi, w, h);
    // Pass 2: the lines.
    const ky = h / (yHi - yLo);
    const yOf = (v) => MARGIN.top + (yHi - v) * ky;
    let vertices = 0;
    ctx.save();
    ctx.beginPath();
    ctx.rect(MARGIN.left, MARGIN.top, w, h);
    ctx.clip();
    ctx.lineJoin = "round";
    for (let s = 0; s < this.series.length; s++) {
      const { index, color, width = 1.6 } = this.series[s];
      ctx.strokeStyle = color;
      ctx.fillStyle = color;
      ctx.lineWidth = width;
      ctx.beginPath();
      if (envelope) {
        // One 1-px rectangle per column from its min to its max, stretched to meet the
        // previous column so steep slopes stay joined. Filling disjoint rectangles is far
        // cheaper than stroking a zig-zag that overlaps itself in every column.
        const mins = this.colMin[s];
        const maxs = this.colMax[s];
        let prevTop = NaN;
        let prevBottom = NaN;
        for (let c = 0; c < w; c++) {
          const mn = mins[c];
          const mx = maxs[c];
          if (!(mn <= mx)) {
            prevTop = NaN;
            continue;
          }
          let top = yOf(mx) - width / 2;
          let bottom = yOf(mn) + width / 2;
          if (prevTop === prevTop) {
            if (top > prevBottom) top = prevBottom - width / 2;
            if (bottom < prevTop) bottom = prevTop + width / 2;
          }
          ctx.rect(MARGIN.left + c, top, 1, bottom - top);
          prevTop = yOf(mx);
          prevBottom = yOf(mn);
          vertices += 2;
        }
        ctx.fill();
        continue;
      } else {
        const kx = w / span;
        let pen = false;
        let lastT = -Infinity;
        for (let i = Math.max(store.first, bounds[0] - 1); i < bounds[w]; i++) {
          const v = store.at(index, i);
          const t = store.t[i & store.mask];
          if (v !== v) {
            pen = false;
            continue;
          }
          const x = MARGIN.left + (t - t0) * kx;
          const y = yOf(v);
          if (pen && t - lastT <= LINE_GAP_S) ctx.lineTo(x, y);
          else ctx.moveTo(x, y);
          pen = true;
          lastT = t;
          vertices += 1;
        }
      }
      ctx.stroke();
    }
    ctx.restore();
    return vertices;
  }

  updateRange(lo, hi) {
    if (!(lo <= hi)) {
      lo = -this.minSpan / 2;
      hi = this.minSpan / 2;
    }
    const mid = (lo + hi) / 2;
    const span = Math.max(hi - lo, this.minSpan);
    lo = mid - span * 0.55;
    hi = mid + span * 0.55;
    const cur = this.hi - this.lo;
    const grows = !(lo >= this.lo && hi <= this.hi);
    const shrinks = span * 1.1 < cur * 0.5;
    if (grows || shrinks || !Number.isFinite(cur)) {
      this.lo = lo;
      this.hi = hi;
    }
  }

  drawAxes(t0, span, yLo, yHi, w, h) {
    const ctx = this.ctx;
    ctx.lineWidth = 1;
    ctx.fillStyle = AXIS_TEXT;
    // y grid and labels
    const step = niceStep((yHi - yLo) / Math.max(2, Math.floor(h / 36)));
    const digits = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (let v = Math.ceil(yLo / step) * step; v <= yHi + 1e-12; v += step) {
      const y = Math.round(MARGIN.top + ((yHi - v) / (yHi - yLo)) * h) + 0.5;
      ctx.strokeStyle = Math.abs(v) < step * 1e-6 ? ZERO : GRID;
      ctx.beginPath();
      ctx.moveTo(MARGIN.left, y);
      ctx.lineTo(MARGIN.left + w, y);
      ctx.stroke();
      ctx.fillText((Math.abs(v) < step * 1e-6 ? 0 : v).toFixed(digits), MARGIN.left - 6, y);
    }
    // x ticks: time before the newest sample
    const tStep = TIME_STEPS_S.find((s) => (s / span) * w >= 70) || TIME_STEPS_S[TIME_STEPS_S.length - 1];
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    ctx.strokeStyle = GRID;
    for (let ago = 0; ago <= span + 1e-9; ago += tStep) {
      const x = Math.round(MARGIN.left + w - (ago / span) * w) + 0.5;
      ctx.beginPath();
      ctx.moveTo(x, MARGIN.top);
      ctx.lineTo(x, MARGIN.top + h);
      ctx.stroke();
      ctx.fillText(ago === 0 ? "now" : `−${formatAgo(ago)}`, Math.min(Math.max(x, MARGIN.left + 14), MARGIN.left + w - 14), MARGIN.top + h + 5);
    }
    ctx.strokeStyle = "#6b737b";
    ctx.strokeRect(MARGIN.left + 0.5, MARGIN.top + 0.5, w - 1, h - 1);
  }
}

function niceStep(raw) {
  if (!(raw > 0)) return 1;
  const p = 10 ** Math.floor(Math.log10(raw));
  const f = raw / p;
  return (f <= 1 ? 1 : f <= 2 ? 2 : f <= 2.5 ? 2.5 : f <= 5 ? 5 : 10) * p;
}

function formatAgo(s) {
  if (s < 60) return `${s} s`;
  if (s < 3600) return s % 60 ? `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}` : `${s / 60} min`;
  return `${s / 3600} h`;
}
