/* The map and its base map: offline Natural Earth land and borders under a graticule, or the operator's tiles. */
export const map = L.map("map", { zoomSnap: 0.25, worldCopyJump: true });
const baseRenderer = L.canvas({ padding: 0.2 });
export const overlay = {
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

export async function drawBaseMap() {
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
    // Latitudes on the right edge, longitudes along the top: clear of the zoom buttons, the
    // scale bar and the attribution.
    L.marker([lat, view.getEast() - 0.055 * (view.getEast() - view.getWest())], {
      interactive: false,
      icon: L.divIcon({ className: "lo-label lo-grid-label", html: `${lat.toFixed(digits)}°`, iconSize: null }),
    }).addTo(overlay.graticule);
  }
  for (let lon = west; lon <= east + 1e-9; lon += step) {
    L.polyline([[south, lon], [north, lon]], style).addTo(overlay.graticule);
    if (lon < view.getWest() || lon > view.getEast()) continue;
    L.marker([view.getNorth() - 0.02 * (view.getNorth() - view.getSouth()), lon], {
      interactive: false,
      icon: L.divIcon({ className: "lo-label lo-grid-label", html: `${lon.toFixed(digits)}°`, iconSize: null }),
    }).addTo(overlay.graticule);
  }
}
