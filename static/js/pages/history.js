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
  const trends = h("section", { id: "history-trends", "data-testid": "history-trends", "aria-labelledby": "history-trends-title" });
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
    h("div", { class: "table-wrap" }, table),
    trends);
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
  showTrends(trends, chosen, ctx);
}

const TREND_COLUMNS = [
  ["date", "Date", (v) => fmt.date(v)],
  ["scenario", "Scenario", (v) => v],
  ["running_s", "Running", (v) => fmt.duration(v)],
  ["distance_m", "Distance (m)", (v) => fmt.num(v, 1)],
  ["push_frequency_per_min", "Pushes (/min)", (v) => fmt.num(v, 1)],
  ["mean_peak_force_n", "Peak force (N)", (v) => fmt.num(v, 0)],
  ["mean_speed_mps", "Mean speed (m/s)", (v) => fmt.num(v, 2)],
  ["symmetry_peak_force_pct", "Symmetry (%)", (v) => fmt.num(v, 0)],
  ["route_time_s", "Route time", (v) => fmt.duration(v)],
];

/** The patient's trend across sessions (computed on the server, cached per session). */
async function showTrends(section, patientId, ctx) {
  const status = h("p", { class: "muted", role: "status" }, "Computing the trend across sessions…");
  fill(section,
    h("h2", { id: "history-trends-title" }, "Trends"),
    h("p", {}, h("a", { href: `/api/patients/${patientId}/trends.pdf`, target: "_blank", rel: "noopener", "data-testid": "history-trends-pdf" }, "Trends (PDF)"),
      " · ", h("a", { href: `/api/patients/${patientId}/trends`, target: "_blank", rel: "noopener" }, "JSON")),
    status);
  let doc;
  try {
    doc = await get(`/api/patients/${patientId}/trends`);
  } catch (err) {
    status.textContent = `The trend could not be computed: ${err.message || err}`;
    return;
  }
  if (!ctx.alive) return;
  if (!doc.points.length) {
    status.textContent = "No analysed sessions yet: the trend starts with the first session that runs.";
    return;
  }
  status.textContent = `${doc.points.length} session${doc.points.length === 1 ? "" : "s"}, oldest first (side figures are the mean of left and right; symmetry > 0: the left did more).`;
  section.append(h("div", { class: "table-wrap" },
    h("table", { class: "data", "data-testid": "history-trends-table" },
      h("caption", { class: "visually-hidden" }, "Figures per session over time"),
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Session"), TREND_COLUMNS.map(([, t]) => h("th", { scope: "col", class: t === "Date" || t === "Scenario" ? null : "num" }, t)))),
      h("tbody", {}, doc.points.map((p) => h("tr", {},
        h("th", { scope: "row" }, `#${p.session_id}`),
        TREND_COLUMNS.map(([k, t, f]) => h("td", { class: t === "Date" || t === "Scenario" ? null : "num" }, f(p[k])))))))));
}

const HEADLINE = [
  ["push_frequency_per_min", "pushes per minute", 1],
  ["mean_peak_force_n", "mean peak force (N)", 0],
  ["mean_speed_mps", "mean speed (m/s)", 2],
  ["distance_m", "distance (m)", 1],
  ["symmetry_peak_force_pct", "peak-force symmetry (%)", 0],
  ["fidelity_rms_pct", "tracking error (% RMS)", 2],
];

/** The figures worth showing from a session's summary: the cached analysis, then scalars. */
function figuresOf(summary) {
  const out = [];
  const head = summary && summary.analysis && summary.analysis.headline;
  if (head) for (const [k, label, digits] of HEADLINE) if (head[k] !== undefined) out.push([label, fmt.num(head[k], digits)]);
  for (const [k, v] of Object.entries(summary || {})) {
    if (v === null || typeof v === "object") continue;
    out.push([k.replace(/_/g, " "), typeof v === "number" ? fmt.num(v, 2) : String(v)]);
  }
  return out;
}

function row(s, places) {
  const sc = places.get(s.scenario_id);
  const duration = s.started_at ? secondsBetween(s.started_at, s.ended_at) : NaN;
  const figures = figuresOf(s.summary);
  return h("tr", { "data-testid": `history-row-${s.id}` },
    h("th", { scope: "row" }, h("a", { href: `#/live/${s.id}` }, `#${s.id}`)),
    h("td", {}, s.started_at ? fmt.dateTime(s.started_at) : `scheduled ${fmt.dateTime(s.scheduled_at)}`),
    h("td", { class: "num" }, s.started_at ? `${fmt.duration(duration)}${s.ended_at ? "" : " (running)"}` : "–"),
    h("td", {}, sc ? sc.title : `scenario ${s.scenario_id}`,
      figures.length ? h("details", {}, h("summary", {}, "figures"),
        h("dl", { class: "facts compact" }, figures.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))))) : null),
    h("td", {}, s.rider ? `virtual: ${s.rider}` : "patient"),
    h("td", {}, stateBadge(s.state, `history-state-${s.id}`)),
    h("td", { class: "num" }, s.samples.toLocaleString(), s.lost_samples ? h("span", { class: "muted" }, ` (${s.lost_samples} lost)`) : null),
    h("td", { class: "row-actions" },
      s.samples
        ? h("a", { href: `/api/sessions/${s.id}/telemetry?format=csv`, download: `session-${s.id}-telemetry.csv`, "data-testid": `history-csv-${s.id}` }, "Telemetry CSV")
        : h("span", { class: "muted" }, "no telemetry"),
      s.samples
        ? [
          h("a", { href: `/api/sessions/${s.id}/report.pdf`, target: "_blank", rel: "noopener", "data-testid": `history-report-${s.id}` }, "Report (PDF)"),
          h("a", { href: `/api/sessions/${s.id}/report.csv`, download: `session-${s.id}-pushes.csv`, "data-testid": `history-pushes-${s.id}` }, "Pushes CSV"),
          h("a", { href: `/api/sessions/${s.id}/report.json`, download: `session-${s.id}-pushes.csv.json`, "data-testid": `history-pushes-meta-${s.id}` }, "Pushes metadata"),
        ]
        : null));
}
