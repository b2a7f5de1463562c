/* Vehicles: upload to an allowlisted connection, follow the live mission, pop-up radars. */
import { ApiError, POLL_MS, api, sleep } from "./api.js";
import { overlay } from "./basemap.js";
import { guarded } from "./messages.js";
import { drawPlan } from "./plan.js";
import { pointName } from "./scenario.js";
import { state } from "./state.js";

export async function loadConnections() {
  const select = document.getElementById("connection");
  const connections = await api("/v1/vehicle/connections");
  select.replaceChildren(...connections.map((c) => new Option(c, c)));
  if (!connections.length) select.append(new Option("none on the allowlist", ""));
}

function chosenConnection() {
  const connection = document.getElementById("connection").value;
  if (!state.planId) throw new Error("plan: plan the scenario first");
  if (!connection) throw new Error("connection: the service's upload allowlist is empty");
  return connection;
}

const STAGES = {
  backup: "reading the vehicle's mission", mission: "sending the mission", verify: "reading it back",
  fence: "sending the fence", "fence verify": "reading the fence back",
  rally: "sending the rally point", "rally verify": "reading the rally point back",
};

function showProgress(progress) {
  // One transfer at a time, counted in its own items (the service's stage, done, total).
  document.getElementById("upload-progress-line").hidden = false;
  const bar = document.getElementById("upload-progress");
  bar.max = Math.max(progress.total, 1);
  bar.value = progress.done;
  document.getElementById("upload-progress-text").textContent =
    `${STAGES[progress.stage] || progress.stage}: ${progress.done}/${progress.total} items`;
}

export async function upload() {
  // Upload and verify only (the vehicle is not started): a job on the service, polled.
  const connection = chosenConnection();
  const status = document.getElementById("upload-status");
  status.textContent = "upload queued…";
  let job = await api(`/v1/plans/${state.planId}/uploads`, { method: "POST", json: { connection } });
  while (job.status === "queued" || job.status === "running") {
    if (job.progress) showProgress(job.progress);
    status.textContent = `upload ${job.id}: ${job.status}`;
    await sleep(POLL_MS);
    job = await api(`/v1/plans/${state.planId}/uploads/${job.id}`);
  }
  if (job.progress) showProgress(job.progress);
  if (job.status === "failed") throw new Error(`upload to ${connection}: ${job.error}`);
  const o = job.outcome;
  status.textContent = `uploaded to ${connection}: ${o.items} items${o.verified ? ", verified" : ""}` +
    `, ${o.fence_items} fence and ${o.rally_items} rally items, in ${o.upload_s.toFixed(2)} s`;
}

export async function uploadAndFly() {
  const connection = chosenConnection();
  const status = document.getElementById("upload-status");
  status.textContent = "uploading…";
  const mission = await api("/v1/missions", { method: "POST", json: { plan_id: state.planId, connection } });
  status.textContent = `live mission ${mission.id}: ${mission.status}`;
  guarded(() => followLive(mission.id)); // runs as long as the stream: not awaited here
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
  const onEvent = (kind, data) => onLiveEvent(kind, data, flown, aircraft);
  // A dropped stream (a restarted service, a Wi-Fi hand-off) is picked up where it broke: the
  // service replays what came after the Last-Event-ID it is sent. It ends for good when the
  // mission does, or when the operator stops following.
  const cursor = { lastId: 0 };
  let retries = 0;
  while (!controller.signal.aborted) {
    try {
      await readEvents(missionId, cursor, controller.signal, onEvent);
      const mission = await api(`/v1/missions/${missionId}`, { signal: controller.signal });
      if (!["starting", "flying", "reconnecting"].includes(mission.status)) return;
      retries = 1; // ended cleanly by something between: once a second at most
    } catch (error) {
      if (controller.signal.aborted) return;
      if (error instanceof ApiError) throw error; // the service answered: nothing to retry
      retries += 1;
    }
    state.live.reconnects = (state.live.reconnects || 0) + 1;
    document.getElementById("upload-status").textContent =
      `live mission ${missionId}: event stream lost, reconnecting (${state.live.reconnects})…`;
    await sleep(Math.min(1000 * retries, 5000));
  }
}

async function readEvents(missionId, cursor, signal, onEvent) {
  // EventSource cannot send an Authorization header: read the stream through fetch.
  const headers = cursor.lastId ? { "Last-Event-ID": String(cursor.lastId) } : {};
  const response = await api(`/v1/missions/${missionId}/events`, { raw: true, headers, signal });
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    // SSE lines may end in CRLF; a chunk ending in a lone CR waits for its LF.
    buffer = (buffer + value).replace(/\r\n/g, "\n");
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut);
      buffer = buffer.slice(cut + 2);
      const id = /^id: ?(.*)$/m.exec(block);
      if (id) cursor.lastId = Number(id[1]);
      const event = /^event: ?(.*)$/m.exec(block);
      const data = block.split("\n").filter((l) => l.startsWith("data:")).map((l) => l.slice(5).trim()).join("\n");
      if (data) onEvent(event ? event[1] : "message", JSON.parse(data));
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
  } else if (kind === "upload_progress") {
    showProgress(data);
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

export async function stopFollowing() {
  if (!state.live) return;
  const mission = await api(`/v1/missions/${state.live.id}`, { method: "DELETE" });
  state.live.abort();
  document.getElementById("upload-status").textContent =
    `live mission ${mission.id}: ${mission.status} (the vehicle flies on with what it holds)`;
}

export async function addPopupRadar(km) {
  if (!state.live) throw new Error("pop-up radar: no live mission on this page");
  const name = pointName("P", state.scenario.radars);
  await api(`/v1/missions/${state.live.id}/updates`, { method: "POST", json: { add_radars: [{ name, ...km }] } });
  state.scenario.radars.push({ name, ...km });
}
