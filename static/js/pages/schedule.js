// Schedule: sessions by day or by week (local days, asked of the API in UTC), and the
// form that schedules one.

import { del, get, post } from "../api.js";
import { auth } from "../auth.js";
import { patientsById, patients as loadPatients, riders as loadRiders, scenariosById, scenarios as loadScenarios } from "../data.js";
import { fmt, h, fill, isoDay, parseDay, stateBadge } from "../dom.js";
import { clearErrors, field, formErrorBox, numberOrNull, radioValue, setOptions, showErrors } from "../forms.js";

const DAY_MS = 86400000;

function startOfWeek(d) {
  const monday = new Date(d);
  monday.setDate(d.getDate() - ((d.getDay() + 6) % 7));
  return monday;
}

function addDays(d, n) {
  const out = new Date(d);
  out.setDate(d.getDate() + n);
  return out;
}

export async function mount(root, ctx) {
  const view = ctx.query.get("view") === "week" ? "week" : "day";
  const day = parseDay(ctx.query.get("date")) || parseDay(isoDay(new Date()));
  const from = view === "week" ? startOfWeek(day) : day;
  const to = addDays(from, view === "week" ? 7 : 1);
  ctx.setTitle(`Schedule — ${view === "week" ? `week of ${fmt.weekday(from)}` : fmt.weekday(day)}`);
  const link = (v, d) => `#/schedule?view=${v}&date=${isoDay(d)}`;
  const step = view === "week" ? 7 : 1;
  const rangeText = view === "week" ? `${fmt.weekday(from)} – ${fmt.weekday(addDays(to, -1))}` : fmt.weekday(day);

  const body = h("div", { id: "schedule-list", "data-testid": "schedule-list", class: view === "week" ? "week-grid" : "day-list" });
  root.append(
    h("div", { class: "page-head" },
      h("h1", {}, "Schedule"),
      auth.canWrite ? h("a", { class: "button primary", href: `#/schedule/new?date=${isoDay(day)}`, id: "schedule-new", "data-testid": "schedule-new" }, "Schedule a session") : null),
    h("div", { class: "toolbar schedule-toolbar" },
      h("div", { class: "segmented", role: "group", "aria-label": "View" },
        h("a", { href: link("day", day), class: "button", "aria-current": view === "day" ? "true" : null, "data-testid": "schedule-view-day" }, "Day"),
        h("a", { href: link("week", day), class: "button", "aria-current": view === "week" ? "true" : null, "data-testid": "schedule-view-week" }, "Week")),
      h("div", { class: "segmented", role: "group", "aria-label": "Dates" },
        h("a", { href: link(view, addDays(day, -step)), class: "button", "data-testid": "schedule-prev" }, view === "week" ? "← Previous week" : "← Previous day"),
        h("a", { href: link(view, parseDay(isoDay(new Date()))), class: "button", "data-testid": "schedule-today" }, "Today"),
        h("a", { href: link(view, addDays(day, step)), class: "button", "data-testid": "schedule-next" }, view === "week" ? "Next week →" : "Next day →")),
      h("form", { class: "inline", onsubmit: (e) => { e.preventDefault(); const d = parseDay(e.target.elements.date.value); if (d) ctx.navigate(link(view, d)); } },
        h("label", { for: "schedule-date" }, "Go to date"),
        h("input", { type: "date", id: "schedule-date", name: "date", "data-testid": "schedule-date", value: isoDay(day) }),
        h("button", { type: "submit" }, "Go"))),
    h("h2", { id: "schedule-range", "data-testid": "schedule-range" }, rangeText),
    body);

  const sessions = await get("/api/sessions", { scheduled_from: from.toISOString(), scheduled_to: to.toISOString(), limit: 1000 });
  const [people, places] = await Promise.all([patientsById(sessions.map((s) => s.patient_id)), scenariosById()]);
  if (!ctx.alive) return;
  sessions.sort((a, b) => Date.parse(a.scheduled_at) - Date.parse(b.scheduled_at));
  const item = (s) => sessionItem(s, people, places, () => mountAgain(root, ctx));
  if (view === "day") {
    fill(body, sessions.length ? h("ol", { class: "sessions" }, sessions.map(item)) : h("p", { class: "muted" }, "No sessions on this day."));
  } else {
    const days = [];
    for (let i = 0; i < 7; i++) {
      const d = addDays(from, i);
      const mine = sessions.filter((s) => {
        const at = new Date(s.scheduled_at);
        return at >= d && at < addDays(d, 1);
      });
      const isToday = isoDay(d) === isoDay(new Date());
      days.push(h("section", { class: `day${isToday ? " today" : ""}`, "aria-labelledby": `day-${i}`, "data-testid": `schedule-day-${isoDay(d)}` },
        h("h3", { id: `day-${i}` }, h("a", { href: link("day", d) }, fmt.weekday(d)), isToday ? h("span", { class: "badge" }, "today") : null),
        mine.length ? h("ol", { class: "sessions" }, mine.map(item)) : h("p", { class: "muted" }, "—")));
    }
    fill(body, days);
  }
}

function mountAgain(root, ctx) {
  ctx.navigate(location.hash);
}

function sessionItem(s, people, places, reload) {
  const p = people.get(s.patient_id);
  const sc = places.get(s.scenario_id);
  const actions = h("div", { class: "row-actions" },
    h("a", { href: `#/live/${s.id}`, "data-testid": `session-open-${s.id}` }, s.state === "scheduled" ? "Open to start" : "Open live"),
    p ? h("a", { href: `#/history/${p.id}` }, "History") : null);
  if (auth.canWrite && s.state === "scheduled") {
    const cancel = h("button", { type: "button", class: "link danger-text", "data-testid": `session-cancel-${s.id}`, onclick: async () => {
      if (cancel.dataset.armed !== "1") {
        cancel.dataset.armed = "1";
        cancel.textContent = "Confirm cancel";
        return;
      }
      try {
        await del(`/api/sessions/${s.id}`);
        reload();
      } catch (err) {
        cancel.replaceWith(h("span", { class: "error-text", role: "alert" }, err.message));
      }
    } }, "Cancel session");
    actions.append(cancel);
  }
  return h("li", { class: "session", "data-testid": `session-${s.id}` },
    h("div", { class: "when" }, h("time", { datetime: s.scheduled_at }, fmt.time(s.scheduled_at)),
      s.planned_duration_s ? h("span", { class: "muted" }, ` · ${fmt.duration(s.planned_duration_s)}`) : null),
    h("div", { class: "who" },
      h("strong", {}, p ? p.full_name : `patient ${s.patient_id}`),
      h("span", { class: "muted" }, ` · ${sc ? sc.title : `scenario ${s.scenario_id}`}`)),
    h("div", { class: "what" }, stateBadge(s.state, `session-state-${s.id}`), " ",
      s.rider ? `virtual rider: ${s.rider}` : "patient pushes", ` · ${s.mode} · ${s.controller}`),
    actions);
}

// ---- schedule a session -------------------------------------------------------------

export async function mountNew(root, ctx) {
  ctx.setTitle("Schedule a session");
  const [people, places, riders] = await Promise.all([loadPatients(), loadScenarios(), loadRiders()]);
  if (!ctx.alive) return;
  const patientId = ctx.query.get("patient") || (people[0] && String(people[0].id)) || "";
  const day = parseDay(ctx.query.get("date"));
  const start = nextSlot(day);
  const form = h("form", { id: "schedule-form", "data-testid": "schedule-form", class: "stack card", novalidate: true },
    h("div", { class: "grid-2" },
      field("schedule", { name: "patient_id", label: "Patient", type: "select", required: true, value: patientId,
        options: people.map((p) => ({ value: p.id, label: `${p.full_name} (${p.identifier})` })) }),
      field("schedule", { name: "wheelchair_id", label: "Wheelchair", type: "select", options: [] ,
        hint: "The chair's mass and geometry go to the engine." }),
      field("schedule", { name: "scenario_id", label: "Scenario", type: "select", required: true, value: ctx.query.get("scenario") || "",
        options: places.map((s) => ({ value: s.id, label: `${s.title} — ${fmt.num(s.length_m, 0)} m, grade ≤ ${fmt.num(s.max_grade_pct, 1)} %` })) }),
      field("schedule", { name: "scheduled_at", label: "Date and time", type: "datetime-local", required: true, value: start,
        hint: "Local time of this device." }),
      field("schedule", { name: "rider", label: "Who pushes", type: "select", value: "",
        options: [{ value: "", label: "The patient pushes" }, ...riders.map((r) => ({ value: r.name, label: `Virtual rider: ${r.name}${r.description ? ` — ${r.description}` : ""}` }))],
        hint: "A virtual rider rehearses the session without a patient." }),
      field("schedule", { name: "planned_duration_min", label: "Planned duration [min]", type: "number", min: 0.5, max: 240, step: 0.5, value: 10,
        hint: "The session stops by itself after this long; empty: until stopped." }),
      field("schedule", { name: "mode", label: "Rendering mode", type: "radio", value: "admittance",
        options: [{ value: "admittance", label: "admittance" }, { value: "paper", label: "paper" }] }),
      field("schedule", { name: "controller", label: "Roller controller", type: "radio", value: "lqr",
        options: [{ value: "lqr", label: "LQR" }, { value: "pid", label: "PID" }] })),
    field("schedule", { name: "notes", label: "Notes", type: "textarea", rows: 3, maxlength: 10000 }),
    formErrorBox("schedule-form-error"),
    h("div", { class: "actions" },
      h("button", { type: "submit", class: "primary", id: "schedule-submit", "data-testid": "schedule-submit", disabled: !auth.canWrite }, "Schedule"),
      h("a", { href: "#/schedule" }, "Cancel")));
  root.append(
    h("nav", { class: "crumbs", "aria-label": "Breadcrumb" }, h("a", { href: "#/schedule" }, "Schedule"), " / new session"),
    h("h1", {}, "Schedule a session"),
    people.length ? form : h("p", {}, "No patients yet. ", h("a", { href: "#/patients/new" }, "Add a patient"), " first."));

  const patientSel = form.elements.patient_id;
  const chairSel = form.elements.wheelchair_id;
  const fillChairs = () => {
    const p = people.find((x) => String(x.id) === patientSel.value);
    const chairs = p ? p.wheelchairs : [];
    setOptions(chairSel, [
      ...chairs.map((c) => ({ value: c.id, label: `${c.name} (${fmt.num(c.chair_mass_kg, 1)} kg)` })),
      { value: "", label: "None — the engine's default chair" },
    ], chairs[0] ? chairs[0].id : "");
  };
  patientSel.addEventListener("change", fillChairs);
  fillChairs();

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(form);
    const local = form.elements.scheduled_at.value;
    const when = local ? new Date(local) : null;
    const minutes = numberOrNull(form.elements.planned_duration_min);
    const body = {
      patient_id: Number(patientSel.value),
      wheelchair_id: chairSel.value ? Number(chairSel.value) : null,
      scenario_id: Number(form.elements.scenario_id.value),
      scheduled_at: when && !Number.isNaN(when.getTime()) ? when.toISOString() : "",
      planned_duration_s: minutes === null ? null : Math.round(minutes * 60),
      rider: form.elements.rider.value || null,
      mode: radioValue(form, "mode"),
      controller: radioValue(form, "controller"),
      notes: form.elements.notes.value,
    };
    const submit = form.querySelector("#schedule-submit");
    submit.disabled = true;
    try {
      const created = await post("/api/sessions", body);
      ctx.navigate(`#/schedule?view=day&date=${isoDay(new Date(created.scheduled_at))}`);
    } catch (err) {
      if (err.status === 401) return;
      for (const item of err.fieldErrors) {
        // The API counts seconds; the form asks for minutes.
        if (item.loc && item.loc[1] === "planned_duration_s") {
          item.type = "duration";
          item.msg = "Between a few seconds and 240 minutes (4 h); leave empty to run until stopped.";
        }
      }
      showErrors(form, err, (loc) => {
        const name = loc[0] === "body" ? loc[1] : null;
        if (name === "planned_duration_s") return "planned_duration_min";
        if (err.status === 404 && !name) return err.message.includes("wheelchair") ? "wheelchair_id" : err.message.includes("scenario") ? "scenario_id" : "patient_id";
        return name;
      });
    } finally {
      submit.disabled = !auth.canWrite;
    }
  });
}

/** The next half hour from now (or 09:00 on a given future day), as datetime-local text. */
function nextSlot(day) {
  let d;
  const today = parseDay(isoDay(new Date()));
  if (day && day.getTime() > today.getTime()) {
    d = new Date(day);
    d.setHours(9, 0, 0, 0);
  } else {
    d = new Date(Math.ceil((Date.now() + 60000) / (DAY_MS / 48)) * (DAY_MS / 48));
  }
  const pad = (n) => String(n).padStart(2, "0");
  return `${isoDay(d)}T${pad(d.getHours())}:${pad(d.getMinutes())}`;
}
