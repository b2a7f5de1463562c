/* The scenario on the map, and editing it: radars and route points added, dragged, deleted; vehicle limits. */
import { map, overlay } from "./basemap.js";
import { toLatLng, toLocalKm, zoneRing } from "./geodesy.js";
import { showError } from "./messages.js";
import { state } from "./state.js";

export function pointName(prefix, list) {
  for (let i = list.length + 1; ; i += 1) {
    const name = `${prefix}${i}`;
    if (!list.some((p) => p.name === name)) return name;
  }
}

export function drawScenario() {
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

export function roundedKm(p) {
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

export function deleteSelected() {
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

export function setMode(mode) {
  state.mode = state.mode === mode ? null : mode;
  for (const [id, m] of [["mode-radar", "radar"], ["mode-waypoint", "route"], ["mode-popup", "popup"]]) {
    document.getElementById(id).setAttribute("aria-pressed", String(state.mode === m));
  }
  document.getElementById("map").classList.toggle("adding", state.mode !== null);
}

export function loadScenario(scenario) {
  state.scenario = scenario;
  state.selected = null;
  state.plan = null;
  overlay.track.clearLayers();
  overlay.crossings.clearLayers();
  document.getElementById("plan-summary").textContent = "Not planned yet.";
  document.getElementById("legs").hidden = true;
  document.getElementById("legend").hidden = true;
  document.getElementById("downloads").hidden = true;
  document.querySelectorAll(".lo-upload").forEach((b) => { b.disabled = true; });
  fillVehicleForm();
  drawScenario();
  const o = scenario.origin;
  const all = [...scenario.route, ...scenario.radars].map((p) => toLatLng(o, p.north_km, p.east_km));
  // No animation: the view is where it will stay as soon as the scenario is drawn.
  map.fitBounds(L.latLngBounds(all).pad(0.15), { animate: false });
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
