/* The scenario frame <-> WGS84. The planner's frame: local north/east km about the scenario
 * origin, the azimuthal equidistant projection on WGS84 (a point (n, e) lies at geodesic distance
 * hypot(n, e) from the origin, at bearing atan2(e, n)); Karney's geodesics do it here, as
 * pymap3d's Vincenty solutions do on the server (a test compares the two at 500 km). */
const WGS84 = geodesic.Geodesic.WGS84;
const ZONE_VERTICES = 96;

export function toLatLng(origin, northKm, eastKm) {
  const distanceM = Math.hypot(northKm, eastKm) * 1000;
  if (distanceM === 0) return L.latLng(origin.lat_deg, origin.lon_deg);
  const bearingDeg = (Math.atan2(eastKm, northKm) * 180) / Math.PI;
  const r = WGS84.Direct(origin.lat_deg, origin.lon_deg, bearingDeg, distanceM);
  return L.latLng(r.lat2, r.lon2);
}

export function toLocalKm(origin, latlng) {
  const r = WGS84.Inverse(origin.lat_deg, origin.lon_deg, latlng.lat, latlng.lng);
  const azimuthRad = (r.azi1 * Math.PI) / 180;
  const km = r.s12 / 1000;
  return { north_km: km * Math.cos(azimuthRad), east_km: km * Math.sin(azimuthRad) };
}

export function zoneRing(origin, radar) {
  // The engagement zone is a circle in the scenario frame (horizontal range <= radius).
  const ring = [];
  for (let i = 0; i < ZONE_VERTICES; i += 1) {
    const a = (2 * Math.PI * i) / ZONE_VERTICES;
    ring.push(toLatLng(origin, radar.north_km + radar.engagement_radius_km * Math.cos(a),
      radar.east_km + radar.engagement_radius_km * Math.sin(a)));
  }
  return ring;
}
