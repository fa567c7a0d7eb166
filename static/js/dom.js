// DOM building and formatting helpers. Every text goes in through text nodes or
// attributes, never innerHTML, so a patient's name or a scenario's description can
// never inject markup.

const BOOLEAN_ATTRS = new Set(["hidden", "disabled", "required", "checked", "selected", "readonly", "multiple", "open"]);

/**
 * h("button", {class: "primary", onclick: fn, "data-testid": "x"}, "Save")
 * Attributes: `class`, `text`, `for`, `on<event>` (functions), booleans, anything else as
 * an attribute. Children: nodes, strings, numbers, arrays; null/undefined/false skipped.
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") el.className = value;
    else if (key === "text") el.textContent = String(value);
    else if (key === "value") el.value = value;
    else if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (BOOLEAN_ATTRS.has(key)) el.setAttribute(key, "");
    else el.setAttribute(key, value === true ? "" : String(value));
  }
  append(el, children);
  return el;
}

export function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

/** Replace the children of `el`. */
export function fill(el, ...children) {
  clear(el);
  return append(el, children);
}

// ---- formatting ---------------------------------------------------------------------

const dateFmt = new Intl.DateTimeFormat(undefined, { year: "numeric", month: "short", day: "numeric" });
const dateTimeFmt = new Intl.DateTimeFormat(undefined, {
  year: "numeric", month: "short", day: "numeric", hour: "2-digit", minute: "2-digit",
});
const timeFmt = new Intl.DateTimeFormat(undefined, { hour: "2-digit", minute: "2-digit" });
const weekdayFmt = new Intl.DateTimeFormat(undefined, { weekday: "long", day: "numeric", month: "short" });

export const fmt = {
  date: (iso) => (iso ? dateFmt.format(new Date(iso)) : "–"),
  dateTime: (iso) => (iso ? dateTimeFmt.format(new Date(iso)) : "–"),
  time: (iso) => (iso ? timeFmt.format(new Date(iso)) : "–"),
  weekday: (d) => weekdayFmt.format(d),
  /** A number with a fixed number of decimals, or a dash. */
  num: (v, digits = 1) => (Number.isFinite(v) ? v.toFixed(digits) : "–"),
  /** Seconds as h:mm:ss or m:ss. */
  duration(s) {
    if (!Number.isFinite(s) || s < 0) return "–";
    const total = Math.round(s);
    const hh = Math.floor(total / 3600);
    const mm = Math.floor((total % 3600) / 60);
    const ss = String(total % 60).padStart(2, "0");
    return hh ? `${hh}:${String(mm).padStart(2, "0")}:${ss}` : `${mm}:${ss}`;
  },
};

/** Seconds between two ISO times (end defaults to now), or NaN. */
export function secondsBetween(startIso, endIso) {
  if (!startIso) return NaN;
  const end = endIso ? Date.parse(endIso) : Date.now();
  return (end - Date.parse(startIso)) / 1000;
}

/** A local date as YYYY-MM-DD (for <input type=date> and URLs). */
export function isoDay(d) {
  return `${d.getFullYear()}-${String(d.getMonth() + 1).padStart(2, "0")}-${String(d.getDate()).padStart(2, "0")}`;
}

/** Parse YYYY-MM-DD as local midnight, or null. */
export function parseDay(text) {
  const m = /^(\d{4})-(\d{2})-(\d{2})$/.exec(text || "");
  if (!m) return null;
  const d = new Date(Number(m[1]), Number(m[2]) - 1, Number(m[3]));
  return Number.isNaN(d.getTime()) ? null : d;
}

/** A badge for a clinic-session or engine state. */
export function stateBadge(state, testid) {
  return h("span", { class: `badge state-${state}`, "data-testid": testid, "data-state": state }, state.replace(/_/g, " "));
}

/** Debounce a function (search boxes). */
export function debounce(fn, ms) {
  let timer = 0;
  return (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), ms);
  };
}
