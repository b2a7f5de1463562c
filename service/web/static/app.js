/* lowobs operator map: one page over the /v1 API (no build step; vendored Leaflet, TopoJSON
 * client, GeographicLib and PMTiles).
 *
 * The scenario frame is the planner's: local north/east km about the scenario origin, the
 * azimuthal equidistant projection on WGS84 (a point (n, e) lies at geodesic distance
 * hypot(n, e) from the origin, at bearing atan2(e, n)); Karney's geodesics do it here, as
 * pymap3d's Vincenty solutions do on the server (a test compares the two at 500 km).
 */
"use strict";

const TOKEN_KEY = "lowobs.token";
const WGS84 = geodesic.Geodesic.WGS84;
const ZONE_VERTICES = 96;
const POLL_MS = 300;

const state = {
  scenario: null, // the scenario document being edited (local km)
  selected: null, // {kind: "radar"|"route", index}
  mode: null, // "radar" | "route" | "popup" | null
  planId: null,
  plan: null, // the /map view of the last plan
  live: null, // {id, abort}
  liveTrack: null, // the flown track's polyline
};

// ---------------------------------------------------------------------------------------------
// Geodesy: the scenario frame <-> WGS84
function toLatLng(origin, northKm, eastKm) {
  const distanceM = Math.hypot(northKm, eastKm) * 1000;
  if (distanceM === 0) return L.latLng(origin.lat_deg, origin.lon_deg);
  const bearingDeg = (Math.atan2(eastKm, northKm) * 180) / Math.PI;
  const r = WGS84.Direct(origin.lat_deg, origin.lon_deg, bearingDeg, distanceM);
  return L.latLng(r.lat2, r.lon2);
}

function toLocalKm(origin, latlng) {
  const r = WGS84.Inverse(origin.lat_deg, origin.lon_deg, latlng.lat, latlng.lng);
  const azimuthRad = (r.azi1 * Math.PI) / 180;
  const km = r.s12 / 1000;
  return { north_km: km * Math.cos(azimuthRad), east_km: km * Math.sin(azimuthRad) };
}

function zoneRing(origin, radar) {
  // The engagement zone is a circle in the scenario frame (horizontal range <= radius).
  const ring = [];
  for (let i = 0; i < ZONE_VERTICES; i += 1) {
    const a = (2 * Math.PI * i) / ZONE_VERTICES;
    ring.push(toLatLng(origin, radar.north_km + radar.engagement_radius_km * Math.cos(a),
      radar.east_km + radar.engagement_radius_km * Math.sin(a)));
  }
  return ring;
}

// ---------------------------------------------------------------------------------------------
// The API: the token only in the Authorization header; errors with their field messages
class ApiError extends Error {
  constructor(status, message, fields) {
    super(message);
    this.status = status;
    this.fields = fields; // {"vehicle.speed_max_km_s": "message", ...}
  }
}

let asking = null; // one dialog however many calls need the token at once

function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

async function askToken() {
  const dialog = document.getElementById("token-dialog");
  const input = document.getElementById("token-input");
  input.value = "";
  dialog.showModal();
  await new Promise((resolve) => dialog.addEventListener("close", resolve, { once: true }));
  sessionStorage.setItem(TOKEN_KEY, input.value.trim());
}

function errorOf(status, body) {
  const detail = body && body.detail;
  if (Array.isArray(detail)) {
    // FastAPI's 422: [{loc: ["body", "vehicle", "speed_max_km_s"], msg}]
    const fields = {};
    const lines = detail.map((d) => {
      const loc = (d.loc || []).filter((p) => p !== "body").join(".");
      fields[loc] = d.msg;
      return `${loc}: ${d.msg}`;
    });
    return new ApiError(status, lines.join("\n"), fields);
  }
  return new ApiError(status, typeof detail === "string" ? detail : `HTTP ${status}`, {});
}

async function api(path, options = {}, retried = false) {
  if (!token()) {
    asking = asking || askToken().finally(() => { asking = null; });
    await asking;
  }
  const headers = { Authorization: `Bearer ${token()}`, ...(options.headers || {}) };
  if (options.json !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch(path, {
    method: options.method || "GET",
    headers,
    body: options.json !== undefined ? JSON.stringify(options.json) : undefined,
  });
  if (response.status === 401 && !retried) {
    sessionStorage.removeItem(TOKEN_KEY);
    return api(path, options, true);
  }
  if (!response.ok) {
    let body = null;
    try { body = await response.json(); } catch (e) { body = null; }
    throw errorOf(response.status, body);
  }
  return options.raw ? response : response.json();
}

// ---------------------------------------------------------------------------------------------
// Messages
function showError(error) {
  const box = document.getElementById("error");
  box.textContent = error instanceof ApiError || error instanceof Error ? error.message : String(error);
  box.hidden = false;
  if (error instanceof ApiError) markFields(error.fields);
}

function clearError() {
  document.getElementById("error").hidden = true;
  markFields({});
}

function markFields(fields) {
  document.querySelectorAll(".field-error").forEach((e) => e.remove());
  document.querySelectorAll("input.invalid").forEach((e) => e.classList.remove("invalid"));
  for (const [field, message] of Object.entries(fields)) {
    const input = document.querySelector(`[data-field="${CSS.escape(field)}"]`);
    if (!input) continue;
    input.classList.add("invalid");
    const note = document.createElement("span");
    note.className = "field-error";
    note.textContent = message;
    input.closest("label").after(note);
  }
}

function setStatus(text) {
  document.getElementById("status").textContent = text;
}

async function guarded(work) {
  try {
    clearError();
    await work();
  } catch (error) {
    showError(error);
    setStatus("");
  }
}

// ---------------------------------------------------------------------------------------------
// The map and its offline base map
const map = L.map("map", { zoomSnap: 0.25, preferCanvas: false, worldCopyJump: true });
const baseRenderer = L.canvas({ padding: 0.2 });
const overlay = {
  graticule: L.layerGroup().addTo(map),
  zones: L.layerGroup().addTo(map),
  straight: L.layerGroup().addTo(map),
  track: L.layerGroup().addTo(map),
  crossings: L.layerGroup().addTo(map),
  points: L.layerGroup().addTo(map),
  flight: L.layerGroup().addTo(map),
};
L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(map);
map.setView([35, -117], 6);

function cssVar(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

function baseMapConfig() {
  // Set by the service in the page itself (no round trip before the first paint).
  return JSON.parse(document.querySelector('meta[name="lowobs-base-map"]').content);
}

async function topology(url) {
  return (await fetch(url)).json();
}

async function drawBaseMap() {
  const config = baseMapConfig();
  if (config.base === "tiles") {
    L.tileLayer(config.url, { attribution: config.attribution, maxZoom: 18 }).addTo(map);
  } else if (config.base === "pmtiles") {
    pmtiles.leafletRasterLayer(new pmtiles.PMTiles(config.url),
      { attribution: config.attribution, maxZoom: 18 }).addTo(map);
  } else {
    // All three are preloaded by the page's Link header. The 1:110m land (56 kB) paints the
    // first map; the 1:50m land (536 kB, 0.2-0.3 s to draw here) replaces it, then borders.
    const detailed = topology(config.detailed_url);
    const countries = topology(config.borders_url);
    const landStyle = { color: cssVar("--coast"), weight: 1, fill: true, fillColor: cssVar("--land"), fillOpacity: 1 };
    const drawLand = (t) => L.geoJSON(topojson.feature(t, t.objects.land), {
      renderer: baseRenderer, interactive: false, style: landStyle,
    }).addTo(map);
    const coarse = drawLand(await topology(config.url));
    map.attributionControl.addAttribution(config.attribution);
    // Drawn after the first frame, so the coarse map shows while the detailed one is built.
    firstPaint().then(() => Promise.all([detailed, countries])).then(([land, borders]) => {
      drawLand(land);
      coarse.remove();
      L.geoJSON(topojson.mesh(borders, borders.objects.countries, (x, y) => x !== y), {
        renderer: baseRenderer, interactive: false,
        style: { color: cssVar("--border"), weight: 1, dashArray: "4 3" },
      }).addTo(map);
      requestAnimationFrame(() => performance.mark("lowobs:detailed-map-paint"));
    });
  }
  drawGraticule();
  map.on("moveend", drawGraticule);
  firstPaint();
}

let painted = null;

function firstPaint() {
  // Resolves once the first map frame is on screen (rAF runs before that frame's paint; the
  // timeout after it runs once it has been painted).
  painted = painted || new Promise((resolve) => requestAnimationFrame(() => setTimeout(() => {
    performance.mark("lowobs:first-map-paint");
    resolve();
  }, 0)));
  return painted;
}

function graticuleStepDeg() {
  const span = map.getBounds().getNorth() - map.getBounds().getSouth();
  const steps = [0.1, 0.25, 0.5, 1, 2, 5, 10, 15, 30];
  return steps.find((s) => span / s <= 10) || 30;
}

function drawGraticule() {
  overlay.graticule.clearLayers();
  const step = graticuleStepDeg();
  const b = map.getBounds().pad(0.2);
  const style = { color: cssVar("--grid"), weight: 0.8, interactive: false, renderer: baseRenderer };
  const west = Math.max(-180, Math.floor(b.getWest() / step) * step);
  const east = Math.min(180, Math.ceil(b.getEast() / step) * step);
  const south = Math.max(-85, Math.floor(b.getSouth() / step) * step);
  const north = Math.min(85, Math.ceil(b.getNorth() / step) * step);
  const digits = step < 1 ? 2 : 0;
  const view = map.getBounds(); // labels at the visible edges (the lines reach past them)
  for (let lat = south; lat <= north + 1e-9; lat += step) {
    L.polyline([[lat, west], [lat, east]], style).addTo(overlay.graticule);
    if (lat < view.getSouth() || lat > view.getNorth()) continue;
    L.marker([lat, view.getWest() + 0.015 * (view.getEast() - view.getWest())], {
      interactive: false,
      icon: L.divIcon({ className: "lo-label lo-grid-label", html: `${lat.toFixed(digits)}°`, iconSize: null }),
    }).addTo(overlay.graticule);
  }
  for (let lon = west; lon <= east + 1e-9; lon += step) {
    L.polyline([[south, lon], [north, lon]], style).addTo(overlay.graticule);
    if (lon < view.getWest() || lon > view.getEast()) continue;
    L.marker([view.getSouth() + 0.06 * (view.getNorth() - view.getSouth()), lon], {
      interactive: false,
      icon: L.divIcon({ className: "lo-label lo-grid-label", html: `${lon.toFixed(digits)}°`, iconSize: null }),
    }).addTo(overlay.graticule);
  }
}

// ---------------------------------------------------------------------------------------------
// The scenario on the map, and editing it
function pointName(prefix, list) {
  for (let i = list.length + 1; ; i += 1) {
    const name = `${prefix}${i}`;
    if (!list.some((p) => p.name === name)) return name;
  }
}

function drawScenario() {
  overlay.zones.clearLayers();
  overlay.points.clearLayers();
  overlay.straight.clearLayers();
  const s = state.scenario;
  if (!s) return;
  const origin = s.origin;
  s.radars.forEach((radar, index) => {
    const radius = radar.engagement_radius_km ?? 40;
    L.polygon(zoneRing(origin, { ...radar, engagement_radius_km: radius }), {
      className: "lo-zone", color: "#c62828", weight: 1.5, fillOpacity: 0.08, interactive: false,
    }).addTo(overlay.zones);
    addPoint("radar", index, radar, "lo-radar-icon");
  });
  L.polyline(s.route.map((p) => toLatLng(origin, p.north_km, p.east_km)), {
    className: "lo-straight", color: "#6b7280", weight: 2, dashArray: "6 6", interactive: false,
  }).addTo(overlay.straight);
  s.route.forEach((point, index) => addPoint("route", index, point, "lo-waypoint-icon"));
  showSelected();
}

function addPoint(kind, index, point, iconClass) {
  const origin = state.scenario.origin;
  const selected = state.selected && state.selected.kind === kind && state.selected.index === index;
  const marker = L.marker(toLatLng(origin, point.north_km, point.east_km), {
    draggable: true, keyboard: true, title: point.name,
    icon: L.divIcon({
      className: `lo-${kind}`, iconSize: [16, 16],
      html: `<div class="${iconClass}${selected ? " lo-selected" : ""}"></div>`,
    }),
  });
  marker.bindTooltip(point.name || `${kind} ${index + 1}`, { permanent: true, direction: "right", className: "lo-label" });
  marker.on("click", () => select(kind, index));
  marker.on("dragend", () => {
    Object.assign(point, roundedKm(toLocalKm(origin, marker.getLatLng())));
    state.selected = { kind, index };
    drawScenario();
  });
  marker.addTo(overlay.points);
}

function roundedKm(p) {
  return { north_km: Math.round(p.north_km * 1000) / 1000, east_km: Math.round(p.east_km * 1000) / 1000 };
}

function select(kind, index) {
  state.selected = { kind, index };
  drawScenario();
}

function showSelected() {
  const box = document.getElementById("selected");
  const del = document.getElementById("delete-selected");
  const sel = state.selected;
  const list = sel && (sel.kind === "radar" ? state.scenario.radars : state.scenario.route);
  const point = list && list[sel.index];
  del.disabled = !point;
  if (!point) {
    box.textContent = "Click a radar or route point.";
    return;
  }
  const ll = toLatLng(state.scenario.origin, point.north_km, point.east_km);
  const zone = sel.kind === "radar" ? ` · zone ${(point.engagement_radius_km ?? 40).toFixed(1)} km` : "";
  box.textContent = `${sel.kind === "radar" ? "Radar" : "Route point"} ${point.name}: ` +
    `${point.north_km.toFixed(2)} km N, ${point.east_km.toFixed(2)} km E · ` +
    `${ll.lat.toFixed(4)}°, ${ll.lng.toFixed(4)}°${zone}`;
}

function deleteSelected() {
  const sel = state.selected;
  if (!sel || !state.scenario) return;
  const list = sel.kind === "radar" ? state.scenario.radars : state.scenario.route;
  if (sel.kind === "route" && list.length <= 2) {
    showError(new Error("route: a route needs at least 2 points"));
    return;
  }
  list.splice(sel.index, 1);
  state.selected = null;
  drawScenario();
}

function setMode(mode) {
  state.mode = state.mode === mode ? null : mode;
  for (const [id, m] of [["mode-radar", "radar"], ["mode-waypoint", "route"], ["mode-popup", "popup"]]) {
    document.getElementById(id).setAttribute("aria-pressed", String(state.mode === m));
  }
  document.getElementById("map").classList.toggle("adding", state.mode !== null);
}

map.on("click", (event) => guarded(async () => {
  if (!state.scenario || !state.mode) return;
  const km = roundedKm(toLocalKm(state.scenario.origin, event.latlng));
  if (state.mode === "radar") {
    state.scenario.radars.push({ name: pointName("R", state.scenario.radars), ...km });
    state.selected = { kind: "radar", index: state.scenario.radars.length - 1 };
  } else if (state.mode === "route") {
    state.scenario.route.push({ name: pointName("W", state.scenario.route), ...km });
    state.selected = { kind: "route", index: state.scenario.route.length - 1 };
  } else if (state.mode === "popup") {
    await addPopupRadar(km);
  }
  setMode(state.mode); // one click, one point
  drawScenario();
}));

function loadScenario(scenario) {
  state.scenario = scenario;
  state.selected = null;
  state.plan = null;
  overlay.track.clearLayers();
  overlay.crossings.clearLayers();
  document.getElementById("plan-summary").textContent = "Not planned yet.";
  document.getElementById("legs").hidden = true;
  document.getElementById("legend").hidden = true;
  document.getElementById("downloads").hidden = true;
  document.getElementById("upload").disabled = true;
  fillVehicleForm();
  drawScenario();
  const o = scenario.origin;
  const all = [...scenario.route, ...scenario.radars].map((p) => toLatLng(o, p.north_km, p.east_km));
  map.fitBounds(L.latLngBounds(all).pad(0.15));
  setStatus(`${scenario.name}: ${scenario.route.length} route points, ${scenario.radars.length} radars`);
}

function fillVehicleForm() {
  const form = document.getElementById("vehicle-form");
  for (const input of form.querySelectorAll("input")) {
    input.value = state.scenario.vehicle[input.name];
  }
}

document.getElementById("vehicle-form").addEventListener("input", (event) => {
  const input = event.target;
  if (!state.scenario) return;
  // Sent as typed: the service validates, and its 422 is shown beside the field.
  state.scenario.vehicle[input.name] = input.value === "" ? null : Number(input.value);
});

// ---------------------------------------------------------------------------------------------
// Planning: submit, follow the job's progress, draw the plan
async function planScenario() {
  if (!state.scenario) throw new Error("scenario: open one first");
  setStatus("queued…");
  const job = await api("/v1/plans", { method: "POST", json: state.scenario });
  state.planId = job.id;
  for (;;) {
    const view = await api(`/v1/plans/${job.id}?include_result=false`);
    const p = view.progress || {};
    if (view.status === "running" || view.status === "queued") {
      const legs = p.legs_total ? `leg ${Math.min((p.legs_done ?? 0) + 1, p.legs_total)} of ${p.legs_total}` : "";
      const starts = p.starts_total ? `, start ${p.starts_done ?? 0} of ${p.starts_total}` : "";
      setStatus(`${view.status} ${legs}${starts}`);
      await new Promise((r) => setTimeout(r, POLL_MS));
      continue;
    }
    if (view.status !== "succeeded") throw new Error(`plan ${job.id}: ${view.status}: ${view.error || "no message"}`);
    break;
  }
  state.plan = await api(`/v1/plans/${job.id}/map`);
  drawPlan(state.plan);
  document.getElementById("upload").disabled = false;
  setStatus(`planned: ${state.plan.legs.length} legs, ${state.plan.expected_detections.toFixed(1)} expected detecting scans`);
}

// P(detected in one scan) = 1 - PND, on a log scale: 1e-4 and below is "practically unseen".
const PND_STOPS = [["#2c7bb6", -4], ["#abd9e9", -3], ["#ffffbf", -2], ["#fdae61", -1], ["#d7191c", 0]];

function pndBin(pnd) {
  const p = Math.max(1 - pnd, 1e-6);
  const level = Math.log10(p);
  for (let i = 0; i < PND_STOPS.length; i += 1) if (level <= PND_STOPS[i][1]) return i;
  return PND_STOPS.length - 1;
}

function drawPlan(view) {
  overlay.track.clearLayers();
  overlay.crossings.clearLayers();
  const origin = view.scenario.origin;
  for (const leg of view.legs) {
    // One polyline per run of samples in the same PND band (a few dozen, not thousands).
    let run = [];
    let bin = null;
    const flush = () => {
      if (run.length > 1) {
        L.polyline(run, {
          className: `lo-track lo-pnd-${bin}`, color: PND_STOPS[bin][0], weight: 4, opacity: 0.95,
        }).bindTooltip(`leg ${leg.index + 1}: ${leg.status}`).addTo(overlay.track);
      }
    };
    for (let i = 0; i < leg.t_s.length; i += 1) {
      const ll = toLatLng(origin, leg.north_km[i], leg.east_km[i]);
      const b = pndBin(leg.pnd[i]);
      if (bin !== null && b !== bin) {
        run.push(ll);
        flush();
        run = [];
      }
      bin = b;
      run.push(ll);
    }
    flush();
  }
  for (const c of view.crossings) {
    const colour = c.aspect === "nose-in" ? "#1b5e20" : c.aspect === "tail-out" ? "#4a148c" : "#e65100";
    L.circleMarker(toLatLng(origin, c.north_km, c.east_km), {
      className: `lo-crossing lo-${c.aspect}`, radius: 6, color: colour, weight: 2, fillOpacity: 0.9, fillColor: "#fff",
    }).bindTooltip(`${c.radar} ${c.kind}: ${c.aspect} (${c.aspect_deg.toFixed(0)}° off nose) at ${c.t_s.toFixed(0)} s`)
      .addTo(overlay.crossings);
  }
  drawLegend(view);
  drawLegTable(view);
  document.getElementById("downloads").hidden = false;
  document.getElementById("plan-summary").textContent =
    `${view.mission_time_s.toFixed(0)} s, ${view.path_length_km.toFixed(1)} km, ` +
    `${view.expected_detections.toFixed(2)} expected detecting scans ` +
    `(straight route ${view.straight_line_expected_detections.toFixed(2)})`;
}

function drawLegend(view) {
  const legend = document.getElementById("legend");
  const noses = view.crossings.filter((c) => c.aspect === "nose-in").length;
  const tails = view.crossings.filter((c) => c.aspect === "tail-out").length;
  legend.innerHTML = `
    <div>Track: P(detected in one scan), reference tables</div>
    <div class="ramp"></div>
    <div class="ticks"><span>≤ 1e-4</span><span>1e-3</span><span>1e-2</span><span>0.1</span><span>1</span></div>
    <ul>
      <li><span style="border-top:2px dashed #6b7280"></span>straight route</li>
      <li><span style="border-top:2px solid #c62828"></span>engagement zone (to scale)</li>
      <li><span style="color:#1b5e20">●</span>nose-in entry (${noses}) · <span style="color:#4a148c">●</span>tail-out exit (${tails}) · <span style="color:#e65100">●</span>beam</li>
    </ul>`;
  legend.hidden = false;
}

function fmtRatio(v, digits = 3) {
  return v === null || v === undefined ? "–" : v.toFixed(digits);
}

function drawLegTable(view) {
  const table = document.getElementById("legs");
  const body = table.querySelector("tbody");
  body.replaceChildren();
  for (const leg of view.legs) {
    const row = document.createElement("tr");
    const name = `${leg.from_name ?? "·"}→${leg.to_name ?? "·"}`;
    // A turn wider than 100 minimum radii is a straight flight.
    const radius = leg.turn_radius_ratio === null || leg.turn_radius_ratio > 100 ? "straight" : fmtRatio(leg.turn_radius_ratio, 2);
    const limits = `v ${fmtRatio(leg.speed_max_ratio)} · r ${radius}`;
    for (const text of [name, leg.status, `${leg.time_s.toFixed(0)} s`, `${leg.length_km.toFixed(1)} km`,
      leg.expected_detections.toFixed(2), limits]) {
      const cell = document.createElement("td");
      cell.textContent = text;
      row.append(cell);
    }
    row.title = "v: highest speed / limit; r: tightest turn radius / minimum";
    body.append(row);
  }
  table.hidden = false;
}

async function download(format) {
  const response = await api(`/v1/plans/${state.planId}/export?format=${format}`, { raw: true });
  const disposition = response.headers.get("Content-Disposition") || "";
  const match = /filename="([^"]+)"/.exec(disposition);
  const blob = await response.blob();
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = match ? match[1] : `lowobs-${state.planId}.${format}`;
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(link.href), 10_000);
}

// ---------------------------------------------------------------------------------------------
// Vehicles: upload to an allowlisted connection, follow the live mission
async function loadConnections() {
  const select = document.getElementById("connection");
  const connections = await api("/v1/vehicle/connections");
  select.replaceChildren(...connections.map((c) => new Option(c, c)));
  if (!connections.length) select.append(new Option("none on the allowlist", ""));
}

async function uploadAndFly() {
  const connection = document.getElementById("connection").value;
  if (!state.planId) throw new Error("plan: plan the scenario first");
  if (!connection) throw new Error("connection: the service's upload allowlist is empty");
  const status = document.getElementById("upload-status");
  status.textContent = "uploading…";
  const mission = await api("/v1/missions", { method: "POST", json: { plan_id: state.planId, connection } });
  status.textContent = `live mission ${mission.id}: ${mission.status}`;
  followLive(mission.id);
}

async function followLive(missionId) {
  if (state.live) state.live.abort();
  const controller = new AbortController();
  state.live = { id: missionId, abort: () => controller.abort() };
  document.getElementById("live").hidden = false;
  overlay.flight.clearLayers();
  const flown = L.polyline([], { className: "lo-flown", color: "#111", weight: 2 }).addTo(overlay.flight);
  state.liveTrack = flown;
  const aircraft = L.marker([0, 0], {
    interactive: false,
    icon: L.divIcon({ className: "lo-aircraft", iconSize: [16, 20], html: '<div class="lo-aircraft-icon"></div>' }),
  });
  // EventSource cannot send an Authorization header: read the stream through fetch.
  const response = await api(`/v1/missions/${missionId}/events`, { raw: true });
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  controller.signal.addEventListener("abort", () => reader.cancel());
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buffer += value;
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut);
      buffer = buffer.slice(cut + 2);
      const event = /^event: (.*)$/m.exec(block);
      const data = block.split("\n").filter((l) => l.startsWith("data:")).map((l) => l.slice(5).trim()).join("\n");
      if (data) onLiveEvent(event ? event[1] : "message", JSON.parse(data), flown, aircraft);
    }
  }
}

function onLiveEvent(kind, data, flown, aircraft) {
  if (kind === "state" && data.vehicle && data.vehicle.lat_deg !== null) {
    const v = data.vehicle;
    const ll = L.latLng(v.lat_deg, v.lon_deg);
    flown.addLatLng(ll);
    aircraft.setLatLng(ll).addTo(overlay.flight);
    const el = aircraft.getElement();
    if (el && v.heading_deg !== null) el.firstChild.style.transform = `rotate(${v.heading_deg}deg)`;
    document.getElementById("live-item").textContent = v.current_seq ?? "–";
    document.getElementById("live-time").textContent =
      data.plan_time_s !== null ? `${data.plan_time_s.toFixed(0)} s into the plan` : "–";
    document.getElementById("live-exposure").textContent =
      data.flown ? `${data.flown.expected_detections.toFixed(2)} scans` : "–";
  } else if (kind === "replan") {
    const line = document.createElement("div");
    line.className = "lo-replan";
    line.textContent = `re-plan of ${data.update_id}: ${data.outcome} (${data.reason})`;
    document.getElementById("live-replans").append(line);
    if (data.outcome === "spliced") guarded(drawLivePlan);
  } else if (kind === "status") {
    document.getElementById("upload-status").textContent = `live mission ${state.live.id}: ${data.status}`;
  }
}

async function drawLivePlan() {
  // The plan in force after a splice, through the same map view as a planned job.
  state.plan = await api(`/v1/missions/${state.live.id}/map`);
  drawPlan(state.plan);
}

async function addPopupRadar(km) {
  if (!state.live) throw new Error("pop-up radar: no live mission on this page");
  const name = pointName("P", state.scenario.radars);
  await api(`/v1/missions/${state.live.id}/updates`, { method: "POST", json: { add_radars: [{ name, ...km }] } });
  state.scenario.radars.push({ name, ...km });
}

// ---------------------------------------------------------------------------------------------
// Controls and keys
async function openBuiltin() {
  const name = document.getElementById("scenario-select").value;
  loadScenario(await api(`/v1/scenarios/${encodeURIComponent(name)}`));
}

document.getElementById("open-builtin").addEventListener("click", () => guarded(openBuiltin));
document.getElementById("scenario-file").addEventListener("change", (event) => guarded(async () => {
  const file = event.target.files[0];
  if (!file) return;
  let scenario;
  try { scenario = JSON.parse(await file.text()); } catch (e) {
    throw new Error(`${file.name}: not JSON (${e.message})`);
  }
  loadScenario(scenario);
}));
document.getElementById("mode-radar").addEventListener("click", () => setMode("radar"));
document.getElementById("mode-waypoint").addEventListener("click", () => setMode("route"));
document.getElementById("mode-popup").addEventListener("click", () => setMode("popup"));
document.getElementById("delete-selected").addEventListener("click", deleteSelected);
document.getElementById("plan").addEventListener("click", () => guarded(planScenario));
document.getElementById("upload").addEventListener("click", () => guarded(uploadAndFly));
document.querySelectorAll("#downloads a").forEach((a) => a.addEventListener("click", (event) => {
  event.preventDefault();
  guarded(() => download(a.dataset.format));
}));

document.addEventListener("keydown", (event) => {
  if (event.target.closest("input, select, textarea, dialog")) return;
  const actions = {
    o: () => guarded(openBuiltin), r: () => setMode("radar"), w: () => setMode("route"),
    x: () => setMode("popup"), p: () => guarded(planScenario), u: () => guarded(uploadAndFly),
    Delete: deleteSelected, Backspace: deleteSelected, Escape: () => setMode(null),
  };
  const action = actions[event.key];
  if (action) {
    event.preventDefault();
    action();
  }
});

async function start() {
  await drawBaseMap();
  await guarded(async () => {
    const names = await api("/v1/scenarios");
    const select = document.getElementById("scenario-select");
    select.replaceChildren(...names.map((n) => new Option(n, n)));
    await loadConnections();
  });
}

start();
