// Scenarios: the library with a map preview and details, and the upload (or replacement)
// of an authored scenario, its errors shown by the field path the API names.

import { del, get, post, put } from "../api.js";
import { auth } from "../auth.js";
import { invalidate, scenarios as loadScenarios } from "../data.js";
import { fmt, h, fill } from "../dom.js";
import { clearErrors, field, formErrorBox, showErrors } from "../forms.js";
import { drawScenario, surfaceColor, surfacesOf } from "../scenario-map.js";

export async function mount(root, ctx) {
  ctx.setTitle("Scenarios");
  const list = await loadScenarios();
  if (!ctx.alive) return;
  const selectedId = Number(ctx.params.id) || (list[0] && list[0].id);
  const detailBox = h("section", { class: "card scenario-detail", id: "scenario-detail", "data-testid": "scenario-detail", "aria-live": "polite" });
  root.append(
    h("div", { class: "page-head" },
      h("h1", {}, "Scenarios"),
      auth.canWrite ? h("a", { class: "button primary", href: "#/scenarios/new", id: "scenario-upload-link", "data-testid": "scenario-upload-link" }, "Upload a scenario") : null),
    h("div", { class: "split" },
      h("nav", { class: "card scenario-list", "aria-label": "Scenario library" },
        h("ul", { id: "scenario-list", "data-testid": "scenario-list" },
          list.map((s) => h("li", {},
            h("a", {
              href: `#/scenarios/${s.id}`, "data-testid": `scenario-link-${s.id}`,
              "aria-current": s.id === selectedId ? "true" : null,
            },
              h("span", { class: "title" }, s.title),
              h("span", { class: "meta" }, `${fmt.num(s.length_m, 0)} m · grade ≤ ${fmt.num(s.max_grade_pct, 1)} % · ${s.builtin ? "built-in" : "authored"}`)))))),
      detailBox));
  if (selectedId) await showDetail(detailBox, selectedId, ctx);
  else detailBox.append(h("p", {}, "The library is empty."));
}

async function showDetail(box, id, ctx) {
  const s = await get(`/api/scenarios/${id}`);
  if (!ctx.alive) return;
  const canvas = h("canvas", {
    id: "scenario-preview", "data-testid": "scenario-preview", class: "map",
    role: "img", "aria-label": `Map of ${s.title}: route ${fmt.num(s.length_m, 0)} m, ${s.goals.length} goal${s.goals.length === 1 ? "" : "s"}, max grade ${fmt.num(s.max_grade_pct, 1)} %, max cross-slope ${fmt.num(s.max_cross_slope_pct, 1)} %.`,
  });
  const surfaces = surfacesOf(s);
  fill(box,
    h("h2", { id: "scenario-title", "data-testid": "scenario-title" }, s.title),
    h("p", { class: "muted" }, `${s.name} · ${s.builtin ? "built-in (read-only)" : "authored in the clinic"}`),
    s.description ? h("p", {}, s.description) : null,
    canvas,
    h("ul", { class: "legend", "aria-label": "Map legend" },
      surfaces.map((n) => h("li", {}, h("span", { class: "swatch", style: `background:${surfaceColor(n)}` }), n)),
      h("li", {}, h("span", { class: "swatch line" }), "route"),
      h("li", {}, h("span", { class: "swatch goal" }), "goal"),
      (s.document.terrain || {}).kind === "grid" ? h("li", {}, "shading: height, lighter is higher") : h("li", {}, "▲▼ grade, ⟂ cross-slope")),
    h("dl", { class: "facts", "data-testid": "scenario-facts" },
      fact("Length", `${fmt.num(s.length_m, 1)} m`),
      fact("Max grade", `${fmt.num(s.max_grade_pct, 1)} %`),
      fact("Max cross-slope", `${fmt.num(s.max_cross_slope_pct, 1)} %`),
      fact("Surfaces", s.surfaces.join(", ")),
      fact("Goals", s.goals.map((g) => g.name).join(", ")),
      fact("Default rider", s.default_rider),
      fact("Terrain", (s.document.terrain || {}).kind || "–"),
      fact("Updated", fmt.dateTime(s.updated_at))),
    h("details", { class: "doc" }, h("summary", {}, "Scenario document (JSON)"),
      h("pre", { tabindex: "0", "data-testid": "scenario-document" }, JSON.stringify(s.document, null, 2))),
    auth.canWrite && !s.builtin ? authoredActions(s, ctx) : null,
    auth.canWrite ? h("p", {}, h("a", { href: `#/schedule/new?scenario=${s.id}` }, "Schedule a session on this scenario")) : null);
  const draw = () => drawScenario(canvas, s);
  draw();
  const observer = new ResizeObserver(draw);
  observer.observe(canvas);
  ctx.onCleanup(() => observer.disconnect());
}

function authoredActions(s, ctx) {
  const message = h("p", { class: "error-box", role: "alert", hidden: true });
  const remove = h("button", { type: "button", class: "danger-outline", "data-testid": "scenario-delete", onclick: async () => {
    if (remove.dataset.armed !== "1") {
      remove.dataset.armed = "1";
      remove.textContent = "Confirm delete";
      return;
    }
    try {
      await del(`/api/scenarios/${s.id}`);
      invalidate("scenario");
      ctx.navigate("#/scenarios");
    } catch (err) {
      message.textContent = err.message;
      message.hidden = false;
    }
  } }, "Delete");
  return h("div", { class: "actions" },
    h("a", { class: "button", href: `#/scenarios/new?replace=${s.id}`, "data-testid": "scenario-replace" }, "Replace document"),
    remove, message);
}

function fact(term, value) {
  return h("div", {}, h("dt", {}, term), h("dd", {}, value));
}

// ---- upload -------------------------------------------------------------------------

const EXAMPLE = {
  format_version: 1,
  title: "Short ramp",
  description: "3 m flat, a 1:12 ramp up, 3 m flat",
  terrain: {
    kind: "track",
    width_m: 1.5,
    segments: [
      { length_m: 3.0, surface: "pavement" },
      { length_m: 4.0, grade_pct: 8.3333, surface: "pavement" },
      { length_m: 3.0, surface: "pavement" },
    ],
  },
};

export async function mountUpload(root, ctx) {
  const replaceId = Number(ctx.query.get("replace")) || null;
  const existing = replaceId ? await get(`/api/scenarios/${replaceId}`) : null;
  if (!ctx.alive) return;
  const title = existing ? `Replace “${existing.title}”` : "Upload a scenario";
  ctx.setTitle(title);
  const file = h("input", { type: "file", id: "scenario-file", "data-testid": "scenario-file", accept: ".json,application/json" });
  const form = h("form", { id: "scenario-form", "data-testid": "scenario-form", class: "stack card", novalidate: true },
    field("scenario", {
      name: "name", label: "Name", required: true, maxlength: 64, autocomplete: "off",
      value: existing ? existing.name : "",
      hint: "Lower-case letters, digits, _ and -, e.g. short_ramp. It names the scenario for good.",
    }),
    h("div", { class: "field" }, h("label", { for: "scenario-file" }, "Load a .json file (optional)"), file),
    field("scenario", {
      name: "document", label: "Scenario document (JSON)", type: "textarea", rows: 18, required: true, spellcheck: "false",
      value: existing ? JSON.stringify(existing.document, null, 2) : "",
      hint: "The format of docs/scenario-format.md. A route steeper than the platform tilts (16.7 %) is refused.",
    }),
    formErrorBox("scenario-form-error"),
    h("div", { class: "actions" },
      h("button", { type: "submit", class: "primary", id: "scenario-submit", "data-testid": "scenario-submit" }, existing ? "Replace" : "Upload"),
      h("button", { type: "button", "data-testid": "scenario-example", onclick: () => {
        form.elements.document.value = JSON.stringify(EXAMPLE, null, 2);
        form.elements.document.focus();
      } }, "Insert an example"),
      h("a", { href: existing ? `#/scenarios/${existing.id}` : "#/scenarios" }, "Cancel")));
  if (existing) form.elements.name.readOnly = true;
  form.elements.document.classList.add("code");
  root.append(
    h("nav", { class: "crumbs", "aria-label": "Breadcrumb" }, h("a", { href: "#/scenarios" }, "Scenarios"), " / ", title),
    h("h1", {}, title), form);

  file.addEventListener("change", async () => {
    const chosen = file.files[0];
    if (!chosen) return;
    form.elements.document.value = await chosen.text();
    if (!form.elements.name.value && !existing) {
      form.elements.name.value = chosen.name.replace(/\.json$/i, "").toLowerCase().replace(/[^a-z0-9_-]/g, "_");
    }
  });

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(form);
    const text = form.elements.document.value;
    let documentValue;
    try {
      documentValue = JSON.parse(text);
    } catch (err) {
      showErrors(form, localError(["body", "document"], `Not valid JSON: ${jsonPosition(err, text)}`));
      return;
    }
    if (!documentValue || typeof documentValue !== "object" || Array.isArray(documentValue)) {
      showErrors(form, localError(["body", "document"], "The document must be a JSON object ({ … })."));
      return;
    }
    const submit = form.querySelector("#scenario-submit");
    submit.disabled = true;
    try {
      const saved = existing
        ? await put(`/api/scenarios/${existing.id}`, { document: documentValue })
        : await post("/api/scenarios", { name: form.elements.name.value.trim(), document: documentValue });
      invalidate("scenario");
      ctx.navigate(`#/scenarios/${saved.id}`);
    } catch (err) {
      if (err.status === 401) return;
      if (err.status === 409 && !existing) {
        showErrors(form, localError(["body", "name"], err.message));
      } else {
        showErrors(form, withPaths(err));
      }
    } finally {
      submit.disabled = false;
    }
  });
}

/** An ApiError-like object for errors found here, shown the same way as the server's. */
function localError(loc, msg) {
  return { fieldErrors: [{ loc, msg }], message: msg };
}

/** Prefix each document error with its field path ("at terrain.segments[1].grade_pct"). */
function withPaths(err) {
  if (!err.fieldErrors.length) return err;
  const items = err.fieldErrors.map((item) => {
    const loc = item.loc || [];
    if (loc[1] !== "document" || loc.length <= 2) return item;
    const path = documentPath(loc.slice(2));
    return { loc, msg: String(item.msg).startsWith(path) ? item.msg : `At ${path}: ${item.msg}` };
  });
  return { fieldErrors: items, message: err.message };
}

/**
 * A field path from a loc: ["terrain", "segments", 2, "grade_pct"] → terrain.segments[2].grade_pct.
 * The server currently names parts as "segments[1]" and may end with the message's
 * words ("grade_pct = 40 is out of range"); only the name before a space is kept.
 */
export function documentPath(parts) {
  let path = "";
  for (const raw of parts) {
    const part = String(raw).split(" ")[0];
    if (!part) continue;
    if (/^\d+$/.test(part)) path += `[${part}]`;
    else path += path ? `.${part}` : part;
  }
  return path || "the document";
}

function jsonPosition(err, text) {
  const m = /position (\d+)/.exec(err.message);
  if (!m) return err.message;
  const pos = Number(m[1]);
  const before = text.slice(0, pos);
  const line = before.split("\n").length;
  const column = pos - before.lastIndexOf("\n");
  return `${err.message.replace(/ in JSON at position \d+.*$/, "")} at line ${line}, column ${column}.`;
}
