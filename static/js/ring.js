// Preallocated ring buffers for the live plots, with a min/max pyramid so a plot can be
// decimated to its pixel columns in time proportional to the columns, not the samples.
//
// Samples are addressed by an absolute index (0, 1, 2, … since the last reset); the ring
// holds the newest `capacity` of them at index & mask. Each pyramid level k aggregates
// blocks of BLOCK^k samples into a min and a max, kept in rings of capacity / BLOCK^k, and
// is updated as samples arrive (a few comparisons per sample). A query for a column snaps
// its range to the level's block boundaries: the error is under a block, which is chosen
// to be at most a quarter of a column.

const BLOCK_SHIFT = 2; // 4 samples per block per level
const LEVELS = 6; // blocks of 4, 16, 64, 256, 1024, 4096 samples

export class SeriesStore {
  /**
   * @param {string[]} names  series names, e.g. ["speed_left_mps", ...]
   * @param {number} capacityLog2  ring size as a power of two (18 → 262 144 samples,
   *   87 min at 50 Hz)
   */
  constructor(names, capacityLog2 = 18) {
    this.names = names;
    this.index = Object.fromEntries(names.map((n, i) => [n, i]));
    this.capacity = 1 << capacityLog2;
    this.mask = this.capacity - 1;
    this.t = new Float64Array(this.capacity);
    this.values = names.map(() => new Float64Array(this.capacity));
    this.levels = [];
    for (let k = 1; k <= LEVELS; k++) {
      const shift = BLOCK_SHIFT * k;
      const size = this.capacity >> shift;
      this.levels.push({
        shift,
        mask: size - 1,
        min: names.map(() => new Float64Array(size)),
        max: names.map(() => new Float64Array(size)),
      });
    }
    this.count = 0; // absolute index of the next sample
    this.version = 0; // bumped on every change, so views know when to redraw
  }

  get length() {
    return Math.min(this.count, this.capacity);
  }

  /** Absolute index of the oldest sample held. */
  get first() {
    return this.count - this.length;
  }

  get lastT() {
    return this.count ? this.t[(this.count - 1) & this.mask] : NaN;
  }

  get firstT() {
    return this.count ? this.t[this.first & this.mask] : NaN;
  }

  reset() {
    this.count = 0;
    this.version++;
  }

  /**
   * Append one sample. `t` must increase; `vals` is indexed like `names`
   * (non-finite values become gaps).
   */
  push(t, vals) {
    const i = this.count;
    const slot = i & this.mask;
    this.t[slot] = t;
    for (let s = 0; s < vals.length; s++) {
      const raw = vals[s];
      const v = Number.isFinite(raw) ? raw : NaN;
      this.values[s][slot] = v;
      for (let k = 0; k < LEVELS; k++) {
        const level = this.levels[k];
        const b = (i >> level.shift) & level.mask;
        const fresh = (i & ((1 << level.shift) - 1)) === 0;
        const mn = level.min[s];
        const mx = level.max[s];
        if (fresh) {
          mn[b] = v === v ? v : Infinity;
          mx[b] = v === v ? v : -Infinity;
        } else if (v === v) {
          if (v < mn[b]) mn[b] = v;
          if (v > mx[b]) mx[b] = v;
        }
      }
    }
    this.count = i + 1;
    this.version++;
  }

  /** First absolute index whose t ≥ time (in [first, count]). */
  lowerBound(time) {
    let lo = this.first;
    let hi = this.count;
    const t = this.t;
    const mask = this.mask;
    while (lo < hi) {
      const mid = (lo + hi) >>> 1;
      if (t[mid & mask] < time) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  /** Value of series `s` at absolute index `i`. */
  at(s, i) {
    return this.values[s][i & this.mask];
  }

  /**
   * Min and max of series `s` over absolute indices [a, b), written to out[0], out[1]
   * (Infinity/-Infinity when there is no finite value). `blockHint` is the largest block
   * size the caller accepts as error (about a quarter of a column).
   */
  minMax(s, a, b, blockHint, out) {
    let mn = Infinity;
    let mx = -Infinity;
    let k = -1;
    for (let j = LEVELS - 1; j >= 0; j--) {
      if (1 << this.levels[j].shift <= blockHint) {
        k = j;
        break;
      }
    }
    if (k < 0) {
      const vals = this.values[s];
      const mask = this.mask;
      for (let i = a; i < b; i++) {
        const v = vals[i & mask];
        if (v < mn) mn = v;
        if (v > mx) mx = v;
      }
    } else {
      const level = this.levels[k];
      const shift = level.shift;
      const half = 1 << (shift - 1);
      // The oldest block may be partly overwritten: start at the first whole one.
      const firstBlock = (this.first + (1 << shift) - 1) >> shift;
      const lastBlock = (this.count - 1) >> shift; // the newest block is valid as far as it goes
      const b0 = Math.max((a + half) >> shift, firstBlock);
      const b1 = Math.min((b + half) >> shift, lastBlock + 1);
      const mins = level.min[s];
      const maxs = level.max[s];
      const bm = level.mask;
      for (let j = b0; j < b1; j++) {
        const lo = mins[j & bm];
        const hi = maxs[j & bm];
        if (lo < mn) mn = lo;
        if (hi > mx) mx = hi;
      }
    }
    out[0] = mn;
    out[1] = mx;
  }

  /** Copy out everything held, oldest first: {t, values[][]} (typed arrays). */
  snapshot() {
    const n = this.length;
    const t = new Float64Array(n);
    const values = this.names.map(() => new Float64Array(n));
    for (let j = 0, i = this.first; j < n; j++, i++) {
      const slot = i & this.mask;
      t[j] = this.t[slot];
      for (let s = 0; s < values.length; s++) values[s][j] = this.values[s][slot];
    }
    return { t, values };
  }

  /**
   * Put older samples before what is held (history fetched or synthesised after live data
   * arrived). `older(push)` must call push(t, vals) in increasing t, all before firstT.
   */
  prepend(older) {
    const held = this.snapshot();
    this.reset();
    const limit = held.t.length ? held.t[0] : Infinity;
    older((t, vals) => {
      if (t < limit) this.push(t, vals);
    });
    const row = new Array(this.names.length);
    for (let j = 0; j < held.t.length; j++) {
      for (let s = 0; s < row.length; s++) row[s] = held.values[s][j];
      this.push(held.t[j], row);
    }
  }
}
