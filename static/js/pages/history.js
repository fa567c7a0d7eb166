// History: a patient's sessions that have run (newest first), their figures and exports.

import { get } from "../api.js";
import { patients as loadPatients, scenariosById } from "../data.js";
import { fmt, h, fill, secondsBetween, stateBadge } from "../dom.js";
import { setOptions } from "../forms.js";

export async function mount(root, ctx) {
  ctx.setTitle("History");
  const people = await loadPatients();
  if (!ctx.alive) return;
  const chosen = ctx.params.patientId || (people[0] && String(people[0].id)) || "";
  const select = h("select", { id: "history-patient", "data-testid": "history-patient", name: "patient" });
  setOptions(select, people.map((p) => ({ value: p.id, label: `${p.full_name} (${p.identifier})` })), chosen);
  select.addEventListener("change", () => ctx.navigate(`#/history/${select.value}`));
  const scheduled = h("input", { type: "checkbox", id: "history-include-scheduled", "data-testid": "history-include-scheduled" });
  const body = h("tbody");
  const summary = h("p", { id: "history-summary", class: "muted", role: "status" });
  const table = h("table", { id: "history-table", "data-testid": "history-table", class: "data" },
    h("caption", { class: "visually-hidden" }, "Sessions of the chosen patient"),
    h("thead", {}, h("tr", {}, ["Session", "Started", "Duration", "Scenario", "Who pushes", "State", "Samples", "Exports"].map((t) =>
      h("th", { scope: "col", class: t === "Samples" || t === "Duration" ? "num" : null }, t)))),
    body);
  root.append(
    h("div", { class: "page-head" }, h("h1", {}, "History")),
    h("div", { class: "toolbar" },
      h("label", { for: "history-patient" }, "Patient"), select,
      h("label", { class: "checkbox", for: "history-include-scheduled" }, scheduled, " Also show scheduled sessions")),
    summary,
    h("div", { class: "table-wrap" }, table));
  if (!chosen) {
    fill(body, h("tr", {}, h("td", { colspan: 8 }, "No patients yet.")));
    return;
  }
  const [sessions, places] = await Promise.all([get("/api/sessions", { patient_id: chosen, limit: 1000 }), scenariosById()]);
  if (!ctx.alive) return;
  const render = () => {
    const rows = sessions
      .filter((s) => scheduled.checked || s.state !== "scheduled")
      .sort((a, b) => Date.parse(b.started_at || b.scheduled_at) - Date.parse(a.started_at || a.scheduled_at));
    fill(body, rows.length ? rows.map((s) => row(s, places)) : h("tr", {}, h("td", { colspan: 8, class: "muted" }, "No sessions have run yet.")));
    const ran = sessions.filter((s) => s.started_at);
    const totalS = ran.reduce((a, s) => a + (secondsBetween(s.started_at, s.ended_at) || 0), 0);
    summary.textContent = `${ran.length} session${ran.length === 1 ? "" : "s"} run, ${fmt.duration(totalS)} in total.`;
  };
  scheduled.addEventListener("change", render);
  render();
}

function row(s, places) {
  const sc = places.get(s.scenario_id);
  const duration = s.started_at ? secondsBetween(s.started_at, s.ended_at) : NaN;
  const figures = Object.entries(s.summary || {});
  return h("tr", { "data-testid": `history-row-${s.id}` },
    h("th", { scope: "row" }, h("a", { href: `#/live/${s.id}` }, `#${s.id}`)),
    h("td", {}, s.started_at ? fmt.dateTime(s.started_at) : `scheduled ${fmt.dateTime(s.scheduled_at)}`),
    h("td", { class: "num" }, s.started_at ? `${fmt.duration(duration)}${s.ended_at ? "" : " (running)"}` : "–"),
    h("td", {}, sc ? sc.title : `scenario ${s.scenario_id}`,
      figures.length ? h("details", {}, h("summary", {}, "figures"),
        h("dl", { class: "facts compact" }, figures.map(([k, v]) => h("div", {}, h("dt", {}, k.replace(/_/g, " ")), h("dd", {}, typeof v === "number" ? fmt.num(v, 2) : String(v)))))) : null),
    h("td", {}, s.rider ? `virtual: ${s.rider}` : "patient"),
    h("td", {}, stateBadge(s.state, `history-state-${s.id}`)),
    h("td", { class: "num" }, s.samples.toLocaleString(), s.lost_samples ? h("span", { class: "muted" }, ` (${s.lost_samples} lost)`) : null),
    h("td", { class: "row-actions" },
      s.samples
        ? h("a", { href: `/api/sessions/${s.id}/telemetry?format=csv`, download: `session-${s.id}-telemetry.csv`, "data-testid": `history-csv-${s.id}` }, "Telemetry CSV")
        : h("span", { class: "muted" }, "no telemetry"),
      h("a", { href: `/api/sessions/${s.id}/report.pdf`, target: "_blank", rel: "noopener", "data-testid": `history-report-${s.id}` }, "Report (PDF)")));
}
