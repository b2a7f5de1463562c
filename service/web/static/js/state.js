/* lowobs operator map: what the page holds (one object, shared by its modules). */
export const state = {
  scenario: null, // the scenario document being edited (local km)
  selected: null, // {kind: "radar"|"route", index}
  mode: null, // "radar" | "route" | "popup" | null
  planId: null,
  plan: null, // the /map view of the last plan
  live: null, // {id, abort}
  liveTrack: null, // the flown track's polyline
};
