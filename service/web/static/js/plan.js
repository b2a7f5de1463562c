/* Planning: submit, follow the job's progress, draw the plan (track by PND, crossings, legs, downloads). */
import { POLL_MS, api, sleep } from "./api.js";
import { overlay } from "./basemap.js";
import { toLatLng } from "./geodesy.js";
import { setStatus } from "./messages.js";
import { state } from "./state.js";

export async function planScenario() {
  if (!state.scenario) throw new Error("scenario: open one first");
  setStatus("queued…");
  const job = await api("/v1/plans", { method: "POST", json: state.scenario });
  state.planId = job.id;
  for (;;) {
    const view = await api(`/v1/plans/${job.id}?include_result=false`);
    const p = view.progress || {};
    if (view.status === "running" || view.status === "queued") {
      // The job's progress (service/jobs.py): leg (1-based), legs, starts_done, starts.
      const legs = p.legs ? `leg ${p.leg ?? (p.legs_done ?? 0) + 1} of ${p.legs}` : "";
      const starts = p.starts ? `, start ${p.starts_done ?? 0} of ${p.starts}` : "";
      setStatus(`${view.status} ${legs}${starts}`);
      await sleep(POLL_MS);
      continue;
    }
    if (view.status !== "succeeded") throw new Error(`plan ${job.id}: ${view.status}: ${view.error || "no message"}`);
    break;
  }
  state.plan = await api(`/v1/plans/${job.id}/map`);
  drawPlan(state.plan);
  document.querySelectorAll(".lo-upload").forEach((b) => { b.disabled = false; });
  const legs = state.plan.legs.length;
  setStatus(`planned: ${legs} leg${legs === 1 ? "" : "s"}, ${state.plan.expected_detections.toFixed(1)} expected detecting scans`);
}

// P(detected in one scan) = 1 - PND, on a log scale: 1e-4 and below is "practically unseen".
const PND_STOPS = [["#2c7bb6", -4], ["#abd9e9", -3], ["#ffffbf", -2], ["#fdae61", -1], ["#d7191c", 0]];

function pndBin(pnd) {
  const p = Math.max(1 - pnd, 1e-6);
  const level = Math.log10(p);
  for (let i = 0; i < PND_STOPS.length; i += 1) if (level <= PND_STOPS[i][1]) return i;
  return PND_STOPS.length - 1;
}

export function drawPlan(view) {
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

export async function download(format) {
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
