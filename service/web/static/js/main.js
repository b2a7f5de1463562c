/* lowobs operator map: one page over the /v1 API, no build step (vendored Leaflet, TopoJSON
 * client, GeographicLib and PMTiles as classic scripts; these ES modules are the page's own). */
import { api } from "./api.js";
import { drawBaseMap, map } from "./basemap.js";
import { toLatLng, toLocalKm } from "./geodesy.js";
import { addPopupRadar, loadConnections, stopFollowing, upload, uploadAndFly } from "./live.js";
import { guarded } from "./messages.js";
import { download, planScenario } from "./plan.js";
import { deleteSelected, drawScenario, loadScenario, pointName, roundedKm, setMode } from "./scenario.js";
import { state } from "./state.js";

// For the browser tests and the console: the page's state and its frame.
window.lowobs = { state, map, toLatLng, toLocalKm };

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
document.getElementById("upload-only").addEventListener("click", () => guarded(upload));
document.getElementById("stop-live").addEventListener("click", () => guarded(stopFollowing));
document.querySelectorAll("#downloads a").forEach((a) => a.addEventListener("click", (event) => {
  event.preventDefault();
  guarded(() => download(a.dataset.format));
}));

document.addEventListener("keydown", (event) => {
  if (event.target.closest("input, select, textarea, dialog")) return;
  const actions = {
    o: () => guarded(openBuiltin), r: () => setMode("radar"), w: () => setMode("route"),
    x: () => setMode("popup"), p: () => guarded(planScenario), u: () => guarded(uploadAndFly),
    U: () => guarded(upload),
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
