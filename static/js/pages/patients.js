// Patients: the searchable list, and one patient's form with their wheelchairs.

import { del, get, patch, post } from "../api.js";
import { auth } from "../auth.js";
import { invalidate } from "../data.js";
import { debounce, fmt, h, fill } from "../dom.js";
import { clearErrors, field, flash, formErrorBox, numberOrNull, showErrors } from "../forms.js";
import { wheelchairSection } from "./wheelchairs.js";

export async function mountList(root, ctx) {
  ctx.setTitle("Patients");
  const search = h("input", {
    type: "search", id: "patient-search", "data-testid": "patient-search", name: "q",
    maxlength: 200, autocomplete: "off", value: ctx.query.get("q") || "",
  });
  const status = h("p", { id: "patient-count", class: "muted", role: "status", "aria-live": "polite" });
  const body = h("tbody");
  const table = h("table", { id: "patient-table", "data-testid": "patient-table", class: "data" },
    h("caption", { class: "visually-hidden" }, "Patients"),
    h("thead", {}, h("tr", {},
      h("th", { scope: "col" }, "Identifier"), h("th", { scope: "col" }, "Name"),
      h("th", { scope: "col" }, "Birth date"), h("th", { scope: "col", class: "num" }, "Body mass [kg]"),
      h("th", { scope: "col" }, "Wheelchairs"), h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions")))),
    body);
  root.append(
    h("div", { class: "page-head" },
      h("h1", {}, "Patients"),
      auth.canWrite ? h("a", { class: "button primary", href: "#/patients/new", id: "patient-new", "data-testid": "patient-new" }, "New patient") : null),
    h("form", { role: "search", class: "toolbar", id: "patient-search-form", onsubmit: (e) => { e.preventDefault(); load(); } },
      h("label", { for: "patient-search" }, "Search by name or identifier"), search,
      h("button", { type: "submit", "data-testid": "patient-search-submit" }, "Search")),
    status,
    h("div", { class: "table-wrap" }, table),
  );

  let seq = 0;
  async function load() {
    const mine = ++seq;
    const q = search.value.trim();
    const rows = await get("/api/patients", { q: q || null, limit: 500 });
    if (mine !== seq || !ctx.alive) return;
    fill(body, rows.length ? rows.map(row) : h("tr", {}, h("td", { colspan: 6, class: "muted" }, q ? `No patient matches “${q}”.` : "No patients yet.")));
    status.textContent = `${rows.length} patient${rows.length === 1 ? "" : "s"}${q ? ` matching “${q}”` : ""}`;
  }
  search.addEventListener("input", debounce(load, 250));
  await load();
}

function row(p) {
  return h("tr", { "data-testid": `patient-row-${p.id}` },
    h("td", {}, p.identifier),
    h("th", { scope: "row" }, h("a", { href: `#/patients/${p.id}`, "data-testid": `patient-link-${p.id}` }, p.full_name)),
    h("td", {}, p.birth_date ? fmt.date(`${p.birth_date}T12:00:00`) : "–"),
    h("td", { class: "num" }, fmt.num(p.body_mass_kg, 1)),
    h("td", {}, p.wheelchairs.length ? p.wheelchairs.map((w) => w.name).join(", ") : "none"),
    h("td", { class: "row-actions" },
      auth.canWrite ? h("a", { href: `#/schedule/new?patient=${p.id}`, "data-testid": `patient-schedule-${p.id}` }, "Schedule") : null,
      h("a", { href: `#/history/${p.id}`, "data-testid": `patient-history-${p.id}` }, "History")));
}

// ---- one patient --------------------------------------------------------------------

const PATIENT_FIELDS = [
  { name: "identifier", label: "Identifier (the clinic's patient number)", required: true, maxlength: 64,
    hint: "Letters, digits and . _ / - only, e.g. MRN-004211.", autocomplete: "off" },
  { name: "full_name", label: "Full name", required: true, maxlength: 200, autocomplete: "off" },
  { name: "birth_date", label: "Birth date", type: "date", hint: "Leave empty if unknown." },
  { name: "body_mass_kg", label: "Body mass [kg]", type: "number", required: true, min: 10, max: 300, step: 0.1, inputmode: "decimal" },
  { name: "notes", label: "Notes", type: "textarea", rows: 4, maxlength: 10000 },
];

export async function mountEdit(root, ctx) {
  const isNew = ctx.params.id === "new";
  const patient = isNew ? null : await get(`/api/patients/${ctx.params.id}`);
  if (!ctx.alive) return;
  const title = isNew ? "New patient" : patient.full_name;
  ctx.setTitle(title);
  const heading = h("h1", {}, title);
  const status = h("p", { class: "status-line", role: "status", "data-testid": "patient-status" });
  const fieldset = h("fieldset", { class: "plain", disabled: !auth.canWrite },
    h("legend", { class: "visually-hidden" }, "Patient"),
    PATIENT_FIELDS.map((f) => field("patient", { ...f, value: patient ? patient[f.name] ?? "" : "" })));
  const form = h("form", { id: "patient-form", "data-testid": "patient-form", class: "stack card", novalidate: true },
    fieldset,
    formErrorBox("patient-form-error"),
    auth.canWrite
      ? h("div", { class: "actions" },
          h("button", { type: "submit", class: "primary", id: "patient-submit", "data-testid": "patient-submit" }, isNew ? "Create patient" : "Save changes"),
          status)
      : h("p", { class: "muted" }, "Observers read only."));
  root.append(
    h("nav", { class: "crumbs", "aria-label": "Breadcrumb" }, h("a", { href: "#/patients" }, "Patients"), " / ", title),
    h("div", { class: "page-head" }, heading,
      patient ? h("div", { class: "head-links" },
        auth.canWrite ? h("a", { class: "button", href: `#/schedule/new?patient=${patient.id}`, "data-testid": "patient-schedule" }, "Schedule a session") : null,
        h("a", { class: "button", href: `#/history/${patient.id}`, "data-testid": "patient-history" }, "History")) : null),
    form,
  );

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(form);
    const values = readPatient(form);
    const submit = form.querySelector("#patient-submit");
    submit.disabled = true;
    try {
      if (isNew) {
        const created = await post("/api/patients", values);
        invalidate("patient");
        ctx.navigate(`#/patients/${created.id}`);
        return;
      }
      const saved = await patch(`/api/patients/${patient.id}`, values);
      invalidate("patient");
      heading.textContent = saved.full_name;
      ctx.setTitle(saved.full_name);
      flash(status, "Saved.");
    } catch (err) {
      if (err.status === 401) return;
      showErrors(form, err, (loc) => (err.status === 409 ? "identifier" : loc[0] === "body" ? loc[1] : null));
    } finally {
      submit.disabled = false;
    }
  });

  if (patient) {
    root.append(await wheelchairSection(patient, ctx));
    if (auth.canWrite) root.append(deleteSection(patient, ctx));
  }
}

function readPatient(form) {
  const value = (name) => form.elements[name].value;
  return {
    identifier: value("identifier").trim(),
    full_name: value("full_name").trim(),
    birth_date: value("birth_date") || null,
    body_mass_kg: numberOrNull(form.elements.body_mass_kg),
    notes: value("notes"),
  };
}

function deleteSection(patient, ctx) {
  const message = h("p", { class: "error-box", role: "alert", hidden: true, "data-testid": "patient-delete-error" });
  const confirmBox = h("div", { class: "confirm", hidden: true },
    h("p", {}, `Delete ${patient.full_name} and their wheelchairs? Patients with sessions cannot be deleted.`),
    h("button", { type: "button", class: "danger", "data-testid": "patient-delete-confirm", onclick: async () => {
      try {
        await del(`/api/patients/${patient.id}`);
        invalidate("patient");
        ctx.navigate("#/patients");
      } catch (err) {
        message.textContent = err.message;
        message.hidden = false;
      }
    } }, "Delete"),
    " ",
    h("button", { type: "button", onclick: () => { confirmBox.hidden = true; } }, "Keep"));
  return h("section", { class: "card danger-zone", "aria-labelledby": "patient-delete-title" },
    h("h2", { id: "patient-delete-title" }, "Delete patient"),
    h("button", { type: "button", class: "danger-outline", "data-testid": "patient-delete", onclick: () => { confirmBox.hidden = false; confirmBox.querySelector("button").focus(); } }, "Delete this patient…"),
    confirmBox, message);
}
