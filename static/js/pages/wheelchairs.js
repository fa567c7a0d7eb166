// A patient's wheelchair profiles (nested under /api/patients/{id}/wheelchairs): a card
// per chair with an edit form that opens in place, and a form to add one.

import { del, get, patch, post } from "../api.js";
import { auth } from "../auth.js";
import { invalidate } from "../data.js";
import { fmt, h, fill } from "../dom.js";
import { clearErrors, field, flash, formErrorBox, numberOrNull, showErrors } from "../forms.js";

const CHAIR_FIELDS = [
  { name: "name", label: "Name", required: true, maxlength: 128, hint: "Make and model, e.g. Küschall K-Series." },
  { name: "chair_mass_kg", label: "Chair mass [kg]", type: "number", required: true, min: 5, max: 150, step: 0.1, inputmode: "decimal" },
  { name: "wheel_radius_m", label: "Wheel radius [m]", type: "number", required: true, min: 0.15, max: 0.4, step: 0.001, inputmode: "decimal", hint: "A 24-inch wheel is about 0.305 m." },
  { name: "rim_radius_m", label: "Hand-rim radius [m]", type: "number", required: true, min: 0.1, max: 0.4, step: 0.001, inputmode: "decimal" },
  { name: "track_width_m", label: "Track width [m]", type: "number", required: true, min: 0.3, max: 1, step: 0.001, inputmode: "decimal", hint: "Between the rear wheels' contact points." },
  { name: "com_offset_m", label: "Centre-of-mass offset [m]", type: "number", required: true, min: 0, max: 0.6, step: 0.001, inputmode: "decimal", hint: "Ahead of the rear axle, chair + user." },
  { name: "yaw_inertia_kgm2", label: "Yaw inertia [kg·m²]", type: "number", min: 1, max: 60, step: 0.1, inputmode: "decimal", hint: "Leave empty to estimate it from the total mass." },
  { name: "notes", label: "Notes", type: "textarea", rows: 2, maxlength: 4000 },
];

const NEW_CHAIR = { name: "", chair_mass_kg: 13, wheel_radius_m: 0.305, rim_radius_m: 0.27, track_width_m: 0.56, com_offset_m: 0.12, yaw_inertia_kgm2: null, notes: "" };

export async function wheelchairSection(patient, ctx) {
  const list = h("div", { class: "chair-list", id: "wheelchair-list", "data-testid": "wheelchair-list" });
  const section = h("section", { class: "card", "aria-labelledby": "wheelchairs-title" },
    h("h2", { id: "wheelchairs-title" }, "Wheelchairs"), list);

  async function reload() {
    const chairs = await get(`/api/patients/${patient.id}/wheelchairs`);
    invalidate("patient");
    if (!ctx.alive) return;
    fill(list, chairs.length ? chairs.map(card) : h("p", { class: "muted" }, "No wheelchair yet: sessions then use the engine's default chair."));
  }

  function card(chair) {
    const holder = h("div", { class: "chair-edit" });
    const summary = h("dl", { class: "facts" },
      fact("Chair mass", `${fmt.num(chair.chair_mass_kg, 1)} kg`),
      fact("Wheel radius", `${fmt.num(chair.wheel_radius_m, 3)} m`),
      fact("Hand-rim radius", `${fmt.num(chair.rim_radius_m, 3)} m`),
      fact("Track width", `${fmt.num(chair.track_width_m, 3)} m`),
      fact("COM offset", `${fmt.num(chair.com_offset_m, 3)} m`),
      fact("Yaw inertia", chair.yaw_inertia_kgm2 == null ? "estimated" : `${fmt.num(chair.yaw_inertia_kgm2, 1)} kg·m²`));
    const edit = h("button", { type: "button", "data-testid": `wheelchair-edit-${chair.id}`, "aria-expanded": "false", onclick: () => {
      const open = !holder.firstChild;
      edit.setAttribute("aria-expanded", String(open));
      fill(holder, open ? chairForm(chair, reload) : null);
      if (open) holder.querySelector("input").focus();
    } }, "Edit");
    const remove = h("button", { type: "button", class: "danger-outline", "data-testid": `wheelchair-delete-${chair.id}`, onclick: async () => {
      if (remove.dataset.armed !== "1") {
        remove.dataset.armed = "1";
        remove.textContent = "Confirm delete";
        return;
      }
      try {
        await del(`/api/patients/${patient.id}/wheelchairs/${chair.id}`);
        await reload();
      } catch (err) {
        remove.textContent = "Delete";
        remove.dataset.armed = "";
        article.append(h("p", { class: "error-box", role: "alert" }, err.message));
      }
    } }, "Delete");
    const article = h("article", { class: "chair", "data-testid": `wheelchair-${chair.id}` },
      h("h3", {}, chair.name),
      summary,
      chair.notes ? h("p", { class: "notes" }, chair.notes) : null,
      auth.canWrite ? h("div", { class: "actions" }, edit, remove) : null,
      holder);
    return article;
  }

  function chairForm(chair, done) {
    const isNew = !chair.id;
    const prefix = isNew ? "wheelchair-new" : `wheelchair-${chair.id}`;
    const status = h("p", { class: "status-line", role: "status" });
    const form = h("form", { id: `${prefix}-form`, "data-testid": isNew ? "wheelchair-form-new" : `wheelchair-form-${chair.id}`, class: "stack chair-form", novalidate: true },
      h("div", { class: "grid-2" }, CHAIR_FIELDS.map((f) => field(prefix, { ...f, value: chair[f.name] ?? "" }, "wheelchair"))),
      formErrorBox(`${prefix}-form-error`),
      h("div", { class: "actions" },
        h("button", { type: "submit", class: "primary", "data-testid": "wheelchair-submit" }, isNew ? "Add wheelchair" : "Save wheelchair"),
        status));
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      clearErrors(form);
      const body = {};
      for (const f of CHAIR_FIELDS) {
        const el = form.elements[f.name];
        body[f.name] = f.type === "number" ? numberOrNull(el) : el.value.trim();
      }
      if (body.yaw_inertia_kgm2 === null) body.yaw_inertia_kgm2 = null; // explicit: estimate it
      try {
        if (isNew) await post(`/api/patients/${patient.id}/wheelchairs`, body);
        else await patch(`/api/patients/${patient.id}/wheelchairs/${chair.id}`, body);
        await done();
        if (isNew) {
          form.reset();
          flash(status, "Wheelchair added.");
        }
      } catch (err) {
        if (err.status !== 401) showErrors(form, err);
      }
    });
    return form;
  }

  await reload();
  if (auth.canWrite) {
    section.append(
      h("details", { class: "add-chair", "data-testid": "wheelchair-add" },
        h("summary", {}, "Add a wheelchair"),
        chairForm(NEW_CHAIR, reload)));
  }
  return section;
}

function fact(term, value) {
  return h("div", {}, h("dt", {}, term), h("dd", {}, value));
}
