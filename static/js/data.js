// Look-ups several pages share (names for ids), cached for a short while so a schedule
// of twenty sessions does not fetch the same patient twenty times.

import { get } from "./api.js";

const TTL_MS = 30000;
const cache = new Map(); // key → {at, promise}

function cached(key, load) {
  const hit = cache.get(key);
  if (hit && Date.now() - hit.at < TTL_MS) return hit.promise;
  const promise = load().catch((err) => {
    cache.delete(key);
    throw err;
  });
  cache.set(key, { at: Date.now(), promise });
  return promise;
}

/** Forget cached data after a change (prefix match: "patient", "scenario"). */
export function invalidate(prefix) {
  for (const key of cache.keys()) if (key.startsWith(prefix)) cache.delete(key);
}

export const scenarios = () => cached("scenarios", () => get("/api/scenarios"));
export const scenario = (id) => cached(`scenario:${id}`, () => get(`/api/scenarios/${id}`));
export const patients = () => cached("patients", () => get("/api/patients", { limit: 500 }));
export const patient = (id) => cached(`patient:${id}`, () => get(`/api/patients/${id}`));

/** Map id → patient for the given ids (one request each, in parallel, cached). */
export async function patientsById(ids) {
  const unique = [...new Set(ids)];
  const rows = await Promise.all(unique.map((id) => patient(id).catch(() => null)));
  return new Map(unique.map((id, i) => [id, rows[i]]));
}

export async function scenariosById() {
  return new Map((await scenarios()).map((s) => [s.id, s]));
}

/** The virtual riders: the server's own list (from the OpenAPI enum), with descriptions. */
const RIDER_TEXT = {
  asymmetric: "right side 25 % weaker; steers to compensate",
  descent_braking: "steady, and brakes with the hands on descents",
  gentle: "unhurried: 0.8 Hz, light pushes, 0.8 m/s",
  spin: "spins on the spot for 25 s, then brakes",
  sprint: "athletic: fast, hard pushes, 1.8 m/s",
  steady: "everyday propulsion: 1 Hz pushes, 1.1 m/s",
};
const FALLBACK_RIDERS = Object.keys(RIDER_TEXT);

export const riders = () =>
  cached("riders", async () => {
    let names = FALLBACK_RIDERS;
    try {
      const doc = await fetch("/openapi.json", { credentials: "same-origin" }).then((r) => r.json());
      const prop = doc.components.schemas.SessionCreate.properties.rider;
      const found = (prop.anyOf || [prop]).find((a) => Array.isArray(a.enum));
      if (found) names = found.enum;
    } catch {
      /* the fallback list was checked against `wheelsim riders --json` */
    }
    return names.map((name) => ({ name, description: RIDER_TEXT[name] || "" }));
  });
