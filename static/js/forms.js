// Form fields with their label, hint and error slot, and the mapping of the API's 422
// answers (`detail[*].loc` / `msg`) onto them. Ids follow one rule, `${prefix}-${name}`
// for the control and `${prefix}-${name}-error` for its message, and each control's
// data-testid is `${testPrefix}-${name}` (testPrefix defaults to prefix).

import { h, clear } from "./dom.js";

/**
 * A labelled control. spec: {name, label, type ("text", "number", "date",
 * "datetime-local", "textarea", "select", "radio", "checkbox", "search", "password",
 * "file"), value, required, min, max, step, hint, options [{value, label}], rows,
 * autocomplete, pattern, maxlength, placeholder, accept}.
 */
export function field(prefix, spec, testPrefix = prefix) {
  const id = `${prefix}-${spec.name}`;
  const hintId = spec.hint ? `${id}-hint` : null;
  const errorId = `${id}-error`;
  const describedBy = [hintId, errorId].filter(Boolean).join(" ");
  const testid = `${testPrefix}-${spec.name}`;
  const error = h("p", { class: "field-error", id: errorId, "data-testid": `${testid}-error`, hidden: true });
  const hint = spec.hint ? h("p", { class: "field-hint", id: hintId }, spec.hint) : null;
  const label = [spec.label, spec.required ? h("span", { class: "req", "aria-hidden": "true" }, " *") : null];

  if (spec.type === "radio") {
    const radios = spec.options.map((opt) =>
      h("label", { class: "radio" },
        h("input", {
          type: "radio", name: spec.name, value: opt.value, id: `${id}-${opt.value}`,
          "data-testid": `${testid}-${opt.value}`, checked: String(spec.value) === String(opt.value),
        }),
        " ", opt.label),
    );
    return h("fieldset", { class: "field radio-group", id, "aria-describedby": describedBy, "data-field": spec.name },
      h("legend", {}, label), hint, h("div", { class: "radios" }, radios), error);
  }

  let control;
  const common = {
    id, name: spec.name, "data-testid": testid, "aria-describedby": describedBy,
    required: spec.required, autocomplete: spec.autocomplete, placeholder: spec.placeholder,
  };
  if (spec.type === "textarea") {
    control = h("textarea", { ...common, rows: spec.rows || 3, maxlength: spec.maxlength, spellcheck: spec.spellcheck });
    control.value = spec.value ?? "";
  } else if (spec.type === "select") {
    control = h("select", common,
      (spec.options || []).map((opt) =>
        h("option", { value: opt.value, selected: String(spec.value ?? "") === String(opt.value) }, opt.label)));
  } else {
    control = h("input", {
      ...common, type: spec.type || "text", min: spec.min, max: spec.max, step: spec.step,
      pattern: spec.pattern, maxlength: spec.maxlength, accept: spec.accept, inputmode: spec.inputmode,
    });
    if (spec.type === "checkbox") control.checked = Boolean(spec.value);
    else if (spec.type !== "file") control.value = spec.value ?? "";
  }
  if (spec.type === "checkbox") {
    return h("div", { class: "field checkbox", "data-field": spec.name },
      h("label", { for: id }, control, " ", label), hint, error);
  }
  return h("div", { class: "field", "data-field": spec.name }, h("label", { for: id }, label), hint, control, error);
}

/** Replace the options of a <select>. */
export function setOptions(select, options, value) {
  clear(select);
  for (const opt of options) {
    select.append(h("option", { value: opt.value, selected: String(value ?? "") === String(opt.value) }, opt.label));
  }
}

/** The value of a radio group inside `form`. */
export function radioValue(form, name) {
  const checked = form.querySelector(`input[name="${name}"]:checked`);
  return checked ? checked.value : null;
}

/** A number from an input, or null when empty. */
export function numberOrNull(input) {
  const text = input.value.trim();
  return text === "" ? null : Number(text);
}

/** Clear the error messages of a form. */
export function clearErrors(form) {
  for (const el of form.querySelectorAll(".field-error")) {
    el.hidden = true;
    el.textContent = "";
  }
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
  const summary = form.querySelector(".form-error");
  if (summary) {
    summary.hidden = true;
    clear(summary);
  }
}

/**
 * Show an error next to its field. `fieldMap(loc)` may rename a loc to a field name
 * (default: loc[1], the first name after "body"). Errors no field claims go to the form's
 * `.form-error` box. Focuses the first invalid control. Returns true if anything shown.
 */
export function showErrors(form, err, fieldMap = defaultFieldOf) {
  clearErrors(form);
  const summary = form.querySelector(".form-error");
  const items = err.fieldErrors.length ? err.fieldErrors : [{ loc: [], msg: err.message }];
  let firstInvalid = null;
  const leftover = [];
  for (const item of items) {
    const name = fieldMap(item.loc || []);
    const wrapper = name ? form.querySelector(`[data-field="${CSS.escape(name)}"]`) : null;
    if (!wrapper) {
      leftover.push(item.msg);
      continue;
    }
    const slot = wrapper.querySelector(".field-error");
    const msg = humanize(item);
    slot.textContent = slot.textContent ? `${slot.textContent} ${msg}` : msg;
    slot.hidden = false;
    const control = wrapper.matches("fieldset") ? wrapper : wrapper.querySelector("input, select, textarea");
    if (control) {
      control.setAttribute("aria-invalid", "true");
      firstInvalid = firstInvalid || (wrapper.matches("fieldset") ? wrapper.querySelector("input") : control);
    }
  }
  if (leftover.length && summary) {
    summary.append(h("p", {}, leftover.join(" ")));
    summary.hidden = false;
  }
  (firstInvalid || summary)?.focus?.();
  return true;
}

function defaultFieldOf(loc) {
  const path = loc[0] === "body" ? loc.slice(1) : loc;
  return path.length ? String(path[0]) : null;
}

/** Pydantic's messages in the words of a form; anything else as the server said it. */
export function humanize(item) {
  const ctx = item.ctx || {};
  switch (item.type) {
    case "missing": return "Required.";
    case "string_too_short": return ctx.min_length === 1 ? "Required." : `At least ${ctx.min_length} characters.`;
    case "string_too_long": return `At most ${ctx.max_length} characters.`;
    case "string_pattern_mismatch": return "Contains characters that are not allowed here (see the hint).";
    case "greater_than_equal": return `Must be at least ${ctx.ge}.`;
    case "greater_than": return `Must be more than ${ctx.gt}.`;
    case "less_than_equal": return `Must be at most ${ctx.le}.`;
    case "less_than": return `Must be less than ${ctx.lt}.`;
    case "float_parsing": case "float_type": case "int_parsing": case "int_type": return "Enter a number.";
    case "date_from_datetime_parsing": case "date_parsing": case "date_type": return "Enter a date.";
    case "datetime_from_date_parsing": case "datetime_parsing": case "datetime_type": return "Enter a date and time.";
    default: return String(item.msg).replace(/^Value error, /, "");
  }
}

/** The error box a form's unclaimed errors go into. */
export function formErrorBox(testid) {
  return h("div", { class: "form-error", role: "alert", tabindex: "-1", "data-testid": testid, hidden: true });
}

/** A polite status line ("Saved."), cleared after a while. */
export function flash(el, text, ms = 4000) {
  el.textContent = text;
  clearTimeout(el._flashTimer);
  el._flashTimer = setTimeout(() => {
    el.textContent = "";
  }, ms);
}
