// The mission map: one WebSocket of frames from the ground station (or a replay of a run), drawn as
// SVG to scale in the mission frame (north up, east right, metres), with the fleet's panel, strip
// charts, the events feed and the operator's controls (POST /api/command with the token).
// Plain JS, no build step, no third-party code. window.ecg exposes the state for tests.
"use strict";

const PHASE_COLOURS = {
  standby: "#3f6fc6", launch: "#7d8590", transit_in: "#8e6ad8", cover: "#2e9d4f", failsafe: "#d7263d",
  exit: "#e39b00", land: "#d46a00", swap: "#1697a6", done: "#8b939c", faulted: "#7a1010",
  lost: "#c2185b", released: "#a07812",
};
const PHASE_NAMES = {
  standby: "standby", launch: "launch", transit_in: "transit in", cover: "cover", failsafe: "fail-safe",
  exit: "exit", land: "land", swap: "swap", done: "done", faulted: "faulted", lost: "lost", released: "released",
};
const SVGNS = "http://www.w3.org/2000/svg";
const TAGS_UP_TO = 12;
// a fleet larger than TAGS_UP_TO gets its markers' ids only: no phase and voltage tags, no site labels
const MAX_EVENTS_SHOWN = 150;
const PAD_PX = 46;

const ecg = {
  scene: null, frame: null, mode: null, controls: null, connected: false,
  history: { t: [], coverage: [], e_c: [] }, trails: {}, events: [],
  transform: null, frames: 0, latencies_ms: [], shownTimeBoot: {}, replay: null,
};
window.ecg = ecg;

const $ = (id) => document.getElementById(id);
function svg(tag, attrs, parent) {
  const el = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) el.setAttribute(k, v);
  if (parent) parent.appendChild(el);
  return el;
}
const fmt = (v, d) => (v === null || v === undefined || !isFinite(v) ? "-" : Number(v).toFixed(d));
function clockText(t) {
  if (t === null || t === undefined) return "-";
  const s = Math.max(0, t), h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60);
  const sec = (s % 60).toFixed(1).padStart(4, "0");
  return `${String(h).padStart(2, "0")}:${String(m).padStart(2, "0")}:${sec}  (${s.toFixed(1)} s)`;
}
const phaseColour = (p) => PHASE_COLOURS[p] || "#555";

// ------------------------------------------------------------------ token (URL fragment, never sent)
(function readToken() {
  const m = /(?:^#|&)token=([^&]+)/.exec(location.hash);
  if (m) {
    $("token").value = decodeURIComponent(m[1]);
    history.replaceState(null, "", location.pathname + location.search);
  }
})();
const isLoopback = ["127.0.0.1", "localhost", "[::1]"].includes(location.hostname) || location.hostname.startsWith("127.");

// ------------------------------------------------------------------ map geometry
function computeTransform() {
  const el = $("map"), W = el.clientWidth, H = el.clientHeight, scene = ecg.scene;
  const r = scene.sensor_radius_m;
  let [[s, w], [n, e]] = scene.bounds_ned_m;
  s -= r * 0.3; w -= r * 0.3; n += r * 0.3; e += r * 0.3;
  const scale = Math.min((W - 2 * PAD_PX) / (e - w), (H - 2 * PAD_PX) / (n - s));
  const ox = (W - scale * (e - w)) / 2 - scale * w, oy = (H + scale * (n - s)) / 2 + scale * s;
  ecg.transform = { scale, ox, oy, W, H, view: { s, w, n, e } };
  el.setAttribute("viewBox", `0 0 ${W} ${H}`);
}
const px = (east) => ecg.transform.ox + ecg.transform.scale * east;
const py = (north) => ecg.transform.oy - ecg.transform.scale * north;
const pts = (list) => list.map(([n, e]) => `${px(e).toFixed(1)},${py(n).toFixed(1)}`).join(" ");

function niceStep(span, target) {
  const raw = span / target, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

let layers = null;
function buildStatic() {
  const map = $("map");
  while (map.firstChild) map.removeChild(map.firstChild);
  buildLegend();  // before measuring the map: the legend takes its height from the map's pane
  computeTransform();
  const scene = ecg.scene, T = ecg.transform, v = T.view;
  const defs = svg("defs", {}, map);
  const clip = svg("clipPath", { id: "clip-q" }, defs);
  svg("polygon", { points: pts(scene.region_ned_m) }, clip);
  svg("rect", { x: 0, y: 0, width: T.W, height: T.H, fill: "#fbfbfa" }, map);
  // density shading (drawn inside Q only)
  const d = scene.density;
  if (d && d.kind !== "uniform" && d.values) {
    const canvas = document.createElement("canvas");
    canvas.width = d.cols; canvas.height = d.rows;
    const ctx = canvas.getContext("2d"), img = ctx.createImageData(d.cols, d.rows);
    for (let r = 0; r < d.rows; r++) for (let c = 0; c < d.cols; c++) {
      const val = d.values[r * d.cols + c], k = ((d.rows - 1 - r) * d.cols + c) * 4;
      img.data[k] = 255 - 40 * val; img.data[k + 1] = 236 - 150 * val; img.data[k + 2] = 200 - 170 * val;
      img.data[k + 3] = 40 + 170 * val;
    }
    ctx.putImageData(img, 0, 0);
    const [n0, e0] = d.origin_ned_m;
    svg("image", { href: canvas.toDataURL(), x: px(e0), y: py(n0 + d.rows * d.cell_m),
      width: T.scale * d.cols * d.cell_m, height: T.scale * d.rows * d.cell_m,
      preserveAspectRatio: "none", "clip-path": "url(#clip-q)", id: "density" }, map);
  }
  // metres grid, labelled on the left (north) and bottom (east)
  const grid = svg("g", { id: "grid" }, map);
  const step = niceStep(Math.max(v.n - v.s, v.e - v.w), 8);
  for (let e = Math.ceil(v.w / step) * step; e <= v.e + 1e-9; e += step) {
    svg("line", { x1: px(e), x2: px(e), y1: py(v.s), y2: py(v.n), class: "grid-line" }, grid);
    svg("text", { x: px(e), y: py(v.s) + 14, class: "grid-label", "text-anchor": "middle" }, grid).textContent = `${+e.toFixed(3)}`;
  }
  for (let n = Math.ceil(v.s / step) * step; n <= v.n + 1e-9; n += step) {
    svg("line", { x1: px(v.w), x2: px(v.e), y1: py(n), y2: py(n), class: "grid-line" }, grid);
    svg("text", { x: px(v.w) - 5, y: py(n) + 4, class: "grid-label", "text-anchor": "end" }, grid).textContent = `${+n.toFixed(3)}`;
  }
  svg("text", { x: px(v.e), y: py(v.s) + 28, class: "grid-label", "text-anchor": "end" }, grid).textContent = "east (m)";
  svg("text", { x: 6, y: py(v.n) - 10, class: "grid-label" }, grid).textContent = "north (m)";
  svg("polygon", { points: pts(scene.region_ned_m), class: "region", id: "region" }, map);
  const cells = svg("g", { id: "cells" }, map);
  const discs = svg("g", { id: "discs" }, map);
  const sites = svg("g", { id: "sites" }, map);
  const labelled = scene.vehicles.length <= TAGS_UP_TO;
  for (const veh of scene.vehicles) {
    const [bn, be] = veh.base_ned_m, [an, ae] = veh.access_ned_m, h = labelled ? 7 : 4;
    svg("rect", { x: px(be) - h, y: py(bn) - h, width: 2 * h, height: 2 * h, class: "base",
      "data-system-id": veh.system_id }, sites);
    if (labelled) svg("text", { x: px(be) + h + 3, y: py(bn) + h + 9, class: "site-label" }, sites).textContent = `B${veh.system_id}`;
    svg("polygon", { points: `${px(ae)},${py(an) - 6} ${px(ae) + 6},${py(an)} ${px(ae)},${py(an) + 6} ${px(ae) - 6},${py(an)}`,
      class: "access", "data-system-id": veh.system_id }, sites);
    if (labelled) svg("text", { x: px(ae) + 8, y: py(an) - 7, class: "site-label" }, sites).textContent = `E${veh.system_id}`;
  }
  const trails = svg("g", { id: "trails" }, map);
  const markers = svg("g", { id: "markers" }, map);
  // north arrow and scale bar
  const nx = T.W - 30, ny = 30;
  svg("polygon", { points: `${nx},${ny - 14} ${nx + 7},${ny + 6} ${nx},${ny + 1} ${nx - 7},${ny + 6}`, class: "north" }, map);
  svg("text", { x: nx, y: ny + 22, "text-anchor": "middle", class: "grid-label" }, map).textContent = "N";
  const barM = niceStep((v.e - v.w) * 0.8, 4), bx = 16, by = T.H - 14;
  svg("line", { x1: bx, x2: bx + barM * T.scale, y1: by, y2: by, class: "scalebar", id: "scalebar",
    "data-metres": barM }, map);
  for (const x of [bx, bx + barM * T.scale]) svg("line", { x1: x, x2: x, y1: by - 5, y2: by + 1, class: "scalebar" }, map);
  svg("text", { x: bx + barM * T.scale / 2, y: by - 6, "text-anchor": "middle", class: "grid-label" }, map).textContent = `${barM} m`;
  layers = { cells, discs, trails, markers, vehicles: {} };
  for (const veh of scene.vehicles) {
    const id = veh.system_id;
    const disc = svg("circle", { class: "disc", r: scene.sensor_radius_m * T.scale, visibility: "hidden" }, discs);
    const cell = svg("polygon", { class: "cell", visibility: "hidden", "data-system-id": id }, cells);
    const trail = svg("polyline", { class: "trail", "data-system-id": id }, trails);
    const g = svg("g", { class: "vehicle", "data-system-id": id, visibility: "hidden" }, markers);
    const ring = svg("circle", { class: "marker-ring", r: 13, visibility: "hidden" }, g);
    const dot = svg("circle", { class: "marker", r: 9 }, g);
    const label = svg("text", { class: "vlabel", "text-anchor": "middle", dy: 4 }, g);
    label.textContent = id;
    const tag = labelled ? svg("text", { class: "vtag", dx: 14, dy: -10 }, g) : null;
    layers.vehicles[id] = { disc, cell, trail, g, ring, dot, tag };
  }
  if (ecg.frame) drawFrame(ecg.frame);
}

function buildLegend() {
  const legend = $("legend");
  legend.textContent = "";
  for (const [p, c] of Object.entries(PHASE_COLOURS)) {
    const item = document.createElement("span");
    item.className = "item";
    const sw = document.createElement("span");
    sw.className = "sw"; sw.style.background = c;
    item.append(sw, PHASE_NAMES[p]);
    legend.append(item);
  }
  const base = document.createElement("span");
  base.className = "item"; base.innerHTML = '<span class="sq"></span> base B<i>n</i> &nbsp;&#9670; access point E<i>n</i>';
  const scene = ecg.scene, note = document.createElement("span");
  note.className = "item note";
  note.textContent = `${scene.density.kind === "uniform" ? "uniform density" : `${scene.density.kind} density (darker: more weight)`}` +
    ` · discs: sensors, r = ${scene.sensor_radius_m} m · dashed: Voronoi cells · ring: returning`;
  legend.append(base, note);
}

// ------------------------------------------------------------------ frames
// DOM writes only where a value changed (a frame of 100 vehicles changes few of them)
function setAttr(el, name, value) {
  const cache = el._ecg || (el._ecg = {});
  if (cache[name] !== value) { el.setAttribute(name, value); cache[name] = value; }
}
const FLYING = ["transit_in", "cover", "failsafe", "exit"];
function drawFrame(frame) {
  if (!layers) return;
  const T = ecg.transform, discR = (ecg.scene.sensor_radius_m * T.scale).toFixed(1);
  for (const v of frame.vehicles) {
    const L = layers.vehicles[v.system_id];
    if (!L) continue;
    const colour = phaseColour(v.phase);
    const known = v.north_m !== null && v.east_m !== null;
    if (known) {
      const x = px(v.east_m).toFixed(1), y = py(v.north_m).toFixed(1);
      setAttr(L.g, "transform", `translate(${x},${y})`);
      setAttr(L.g, "visibility", "visible");
      setAttr(L.g, "data-time-boot-ms", v.position_time_boot_ms === null ? "" : String(v.position_time_boot_ms));
      const flying = FLYING.includes(v.phase) || (v.phase === "lost" && FLYING.includes(v.resume_phase));
      setAttr(L.disc, "cx", x); setAttr(L.disc, "cy", y); setAttr(L.disc, "r", discR);
      setAttr(L.disc, "fill", colour); setAttr(L.disc, "stroke", colour);
      setAttr(L.disc, "visibility", flying ? "visible" : "hidden");
    } else {
      setAttr(L.g, "visibility", "hidden");
      setAttr(L.disc, "visibility", "hidden");
    }
    setAttr(L.g, "data-phase", v.phase);
    setAttr(L.dot, "fill", colour);
    setAttr(L.ring, "stroke", PHASE_COLOURS.exit);
    setAttr(L.ring, "visibility", v.returning ? "visible" : "hidden");
    const volts = v.voltage_v === null ? "" : ` ${fmt(v.voltage_v, 2)} V`;
    const tag = `${PHASE_NAMES[v.phase] || v.phase}${v.returning ? " (returning)" : ""}${volts}`;
    if (L.tag && L.tagText !== tag) { L.tag.textContent = tag; L.tagText = tag; }
    if (v.cell) {
      let cellPts = "";  // flat [n0, e0, n1, e1, ...]
      for (let k = 0; k + 1 < v.cell.length; k += 2) cellPts += `${px(v.cell[k + 1]).toFixed(1)},${py(v.cell[k]).toFixed(1)} `;
      setAttr(L.cell, "points", cellPts);
      setAttr(L.cell, "visibility", "visible");
    } else setAttr(L.cell, "visibility", "hidden");
    const trail = ecg.trails[v.system_id] || [];
    const head = known ? ` ${px(v.east_m).toFixed(1)},${py(v.north_m).toFixed(1)}` : "";
    if (L.trailFrom !== trail) { L.trailFrom = trail; L.trailPts = pts(trail); }  // the trail changes at 1 Hz
    setAttr(L.trail, "points", L.trailPts + head);
    setAttr(L.trail, "stroke", colour);
  }
}

function drawHeader(frame) {
  $("clock").textContent = clockText(frame.t_s);
  const c = frame.clock || {};
  if (ecg.mode === "replay" && ecg.replay) {
    $("speed").textContent = `replay x${+ecg.replay.speed.toFixed(2)}${ecg.replay.playing ? "" : " (paused)"}`;
  } else {
    const set = c.speedup === null || c.speedup === undefined ? "virtual clock" : `x${fmt(c.speedup, 1)} set`;
    $("speed").textContent = `${set} · x${fmt(c.measured_speed, 1)} measured`;
  }
  const m = frame.mission, st = $("state");
  st.textContent = m.state + (m.ending ? ` (${m.end_reason}: ${m.end_mode})` : "");
  st.className = "badge " + (m.state === "running" ? "ok" : m.ending ? "warn" : m.finished ? "" : "");
  $("held").hidden = !m.launches_held;
  $("hold").textContent = m.launches_held ? "Resume launches" : "Hold launches";
  const cov = $("coverage");
  cov.textContent = fmt(frame.coverage, 3);
  cov.dataset.value = frame.coverage === null ? "" : String(frame.coverage);
  cov.dataset.t = frame.metrics_t_s === null ? "" : String(frame.metrics_t_s);
  $("coverage-t").textContent = frame.metrics_t_s === null ? "" : `at t = ${fmt(frame.metrics_t_s, 1)} s`;
  const ec = $("ec");
  ec.textContent = frame.e_c === null || frame.e_c === undefined ? "-" : Number(frame.e_c).toPrecision(3);
  ec.dataset.value = frame.e_c === null || frame.e_c === undefined ? "" : String(frame.e_c);
  drawCounters(frame.counters || {});
}

function counter(label, value, bad, key) {
  const el = document.createElement("span");
  el.className = "c" + (bad ? " bad" : "");
  if (key) el.dataset.key = key;
  el.append(`${label} `);
  const b = document.createElement("b");
  b.textContent = value;
  el.append(b);
  return el;
}
let countersShown = "";
function drawCounters(c) {
  const key = JSON.stringify(c);
  if (key === countersShown) return;
  countersShown = key;
  const box = $("counters");
  box.textContent = "";
  const m = c.mission || {};
  box.append(counter("dockings", `${m.dockings_succeeded ?? "-"}/${m.dockings_attempted ?? "-"}`, false, "dockings"));
  box.append(counter("fail-safes", m.failsafe_activations ?? "-", (m.failsafe_activations || 0) > 0, "failsafes"));
  box.append(counter("launches", m.launches ?? "-", false, "launches"));
  box.append(counter("released", m.released ?? "-", (m.released || 0) > 0, "released"));
  const inv = c.invariants || {};
  const kinds = Object.entries(inv).filter(([k, v]) => k !== "total" && v > 0).map(([k, v]) => `${k} ${v}`).join(", ");
  box.append(counter("invariant violations", `${inv.total ?? "-"}${kinds ? ` (${kinds})` : ""}`, (inv.total || 0) > 0, "invariants"));
  const rej = c.rejected || {};
  const total = Object.values(rej).reduce((a, b) => a + (typeof b === "number" ? b : 0), 0);
  const which = Object.entries(rej).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${v}`).join(", ");
  box.append(counter("rejected frames", `${total}${which ? ` (${which})` : ""}`, false, "rejected"));
  if (c.web && ecg.mode === "live") box.append(counter("pages", c.web.pages ?? "-", false, "pages"));
}

// the fleet's panel: one row per vehicle, built once, its texts and marks updated per frame
function voltageScale() {
  const s = ecg.scene, lo = s.v_empty_v - 0.3, hi = Math.max(12.7, s.charged_voltage_v + 0.3), W = 70;
  return { W, H: 12, x: (val) => Math.max(0, Math.min(W, ((val - lo) / (hi - lo)) * W)) };
}
function buildRow(v) {
  const tr = document.createElement("tr");
  tr.dataset.systemId = v.system_id;
  for (let k = 0; k < 8; k++) tr.insertCell();
  const c = tr.cells;
  c[0].textContent = v.system_id;
  c[1].textContent = v.autopilot;
  const chip = document.createElement("span");
  chip.className = "chip";
  c[2].appendChild(chip);
  const volt = document.createElement("span");
  volt.className = "volt";
  const S = voltageScale();
  const bar = document.createElementNS(SVGNS, "svg");
  bar.setAttribute("width", S.W); bar.setAttribute("height", S.H); bar.setAttribute("class", "vbar");
  svg("rect", { x: 0, y: 1, width: S.W, height: S.H - 2, fill: "#eceff3", stroke: "#c5cbd3" }, bar);
  const fill = svg("rect", { x: 0, y: 2, width: 0, height: S.H - 4 }, bar);
  const vs = S.x(ecg.scene.v_s_v);
  svg("line", { x1: vs, x2: vs, y1: 0, y2: S.H, stroke: "#1d232b", "stroke-width": 2, class: "mark-vs" }, bar);
  const crit = svg("line", { y1: 0, y2: S.H, stroke: "#d7263d", "stroke-width": 2, class: "mark-vcrit" }, bar);
  const text = document.createElement("span");
  text.className = "vtext";
  const critText = document.createElement("span");
  critText.className = "vcrit";
  critText.title = "v_crit: below it the vehicle docks at once (fail-safe)";
  volt.append(bar, text, critText);
  c[3].appendChild(volt);
  c[7].className = "ctl";
  if (ecg.mode === "live" && ecg.controls && ecg.controls.available) {
    const b = document.createElement("button");
    b.type = "button"; b.textContent = "Return"; b.className = "return-one"; b.dataset.systemId = v.system_id;
    b.addEventListener("click", () => ask(`Return vehicle ${v.system_id} to its base now?`,
      { command: "return_vehicle", system_id: v.system_id }));
    c[7].appendChild(b);
  }
  tr._ecg = { chip, fill, crit, text, critText, button: c[7].firstChild, last: {}, cells: [...c], id: String(v.system_id) };
  return tr;
}
function setText(el, text, cache, key) {
  if (cache[key] !== text) { el.textContent = text; cache[key] = text; }
}
function drawVehicles(frame) {
  const body = document.querySelector("#vehicles tbody");
  const rows = body.rows, S = voltageScale();
  const trs = rowsShown.length === rows.length ? rowsShown : (rowsShown = [...rows]);
  frame.vehicles.forEach((v, i) => {
    let tr = trs[i];
    if (!tr || tr._ecg.id !== String(v.system_id)) {
      const fresh = buildRow(v);
      if (tr) body.replaceChild(fresh, tr); else body.appendChild(fresh);
      tr = trs[i] = fresh;
    }
    const E = tr._ecg, last = E.last, c = E.cells;
    const phaseText = (PHASE_NAMES[v.phase] || v.phase) + (v.resume_phase ? ` (${v.resume_phase})` : "") +
      (v.returning ? " returning" : "") + (v.release_reason ? ` (${v.release_reason})` : "");
    setText(E.chip, phaseText, last, "phase");
    if (last.colour !== v.phase) { E.chip.style.background = phaseColour(v.phase); c[2].dataset.phase = v.phase; last.colour = v.phase; }
    setText(E.text, `${fmt(v.voltage_v, 2)} V`, last, "volts");
    setAttr(E.text, "data-value", v.voltage_v === null ? "" : String(v.voltage_v));
    setText(E.critText, fmt(v.v_crit_v, 2), last, "crit");
    if (v.voltage_v !== null) {
      const colour = v.v_crit_v !== null && v.voltage_v <= v.v_crit_v ? "#d7263d" : v.voltage_v < ecg.scene.v_s_v ? "#e39b00" : "#2e9d4f";
      setAttr(E.fill, "width", S.x(v.voltage_v).toFixed(1)); setAttr(E.fill, "fill", colour);
    } else setAttr(E.fill, "width", "0");
    if (v.v_crit_v !== null) {
      const x = S.x(v.v_crit_v).toFixed(1);
      setAttr(E.crit, "x1", x); setAttr(E.crit, "x2", x); setAttr(E.crit, "visibility", "visible");
    } else setAttr(E.crit, "visibility", "hidden");
    setText(c[4], fmt(v.alpha, 2), last, "alpha");
    const age = v.link_age_s === null || v.link_age_s === undefined ? "" : ` ${fmt(v.link_age_s, 1)} s`;
    setText(c[5], (v.link_alive ? "ok" : "LOST") + age, last, "link");
    if (last.alive !== v.link_alive) { c[5].className = v.link_alive ? "" : "lost"; last.alive = v.link_alive; }
    setText(c[6], String(v.cycles_done ?? "-"), last, "cycles");
    const off = !["launch", "transit_in", "cover"].includes(v.phase);
    if (E.button && last.off !== off) { E.button.disabled = off; last.off = off; }
    const tip = [v.mode && `mode ${v.mode}${v.armed ? ", armed" : ""}`, v.failsafes && `autopilot failsafes: ${v.failsafes}`,
      v.model_rate !== null && v.model_rate !== undefined && `pack drains x${fmt(v.model_rate, 2)} the model${v.battery_model_disagreement ? " (disagrees)" : ""}`,
      v.reason && `why: ${v.reason}`].filter(Boolean).join("\n");
    if (last.tip !== tip) { tr.title = tip; last.tip = tip; }
  });
  while (rows.length > frame.vehicles.length) body.deleteRow(rows.length - 1);
  if (trs.length !== rows.length) rowsShown = [...rows];
}
let rowsShown = [];

// ------------------------------------------------------------------ charts
// the charts' sizes, kept by a ResizeObserver: reading clientWidth in a frame would force a layout
const chartBox = new Map();
const chartObserver = new ResizeObserver((entries) => {
  for (const e of entries) chartBox.set(e.target, [e.contentRect.width, e.contentRect.height]);
  chartsShown = "";
  if (ecg.scene) drawCharts();
});
function drawChart(canvas, t, y, opts) {
  if (!chartBox.has(canvas)) { chartBox.set(canvas, [canvas.clientWidth, canvas.clientHeight]); chartObserver.observe(canvas); }
  const dpr = window.devicePixelRatio || 1, [W, H] = chartBox.get(canvas);
  if (canvas.width !== Math.round(W * dpr)) { canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr); }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, W, H);
  const L = 40, R = 8, Tp = 6, B = 16;
  let t0 = t.length ? t[0] : 0, t1 = t.length ? t[t.length - 1] : 1;
  if (opts.tEnd !== undefined && opts.tEnd !== null) t1 = Math.max(t1, opts.tEnd);
  if (t1 - t0 < 1) t1 = t0 + 1;
  let ymax = opts.ymax;
  if (ymax === undefined) { ymax = 0; for (const v of y) if (v !== null && v > ymax) ymax = v; ymax = ymax > 0 ? ymax * 1.1 : 1; }
  const X = (v) => L + ((v - t0) / (t1 - t0)) * (W - L - R), Y = (v) => H - B - (v / ymax) * (H - B - Tp);
  ctx.strokeStyle = "#d9dde3"; ctx.fillStyle = "#6b7380"; ctx.font = "10px sans-serif"; ctx.lineWidth = 1;
  for (const f of [0, 0.5, 1]) {
    ctx.beginPath(); ctx.moveTo(L, Y(f * ymax)); ctx.lineTo(W - R, Y(f * ymax)); ctx.stroke();
    ctx.fillText(opts.tick(f * ymax), 2, Y(f * ymax) + 3);
  }
  ctx.fillText(`${t0.toFixed(0)} s`, L, H - 3);
  ctx.textAlign = "right"; ctx.fillText(`${t1.toFixed(0)} s`, W - R, H - 3); ctx.textAlign = "left";
  ctx.strokeStyle = opts.colour; ctx.lineWidth = 1.5; ctx.beginPath();
  let pen = false;
  const stride = Math.max(1, Math.floor(t.length / (W * 2)));
  for (let i = 0; i < t.length; i += stride) {
    const v = y[i];
    if (v === null) { pen = false; continue; }
    if (pen) ctx.lineTo(X(t[i]), Y(v)); else { ctx.moveTo(X(t[i]), Y(v)); pen = true; }
  }
  if (t.length && y[t.length - 1] !== null) ctx.lineTo(X(t[t.length - 1]), Y(y[t.length - 1]));
  ctx.stroke();
  if (opts.cursor !== undefined && opts.cursor !== null) {
    ctx.strokeStyle = "#1d232b"; ctx.setLineDash([3, 3]); ctx.beginPath();
    ctx.moveTo(X(opts.cursor), Tp); ctx.lineTo(X(opts.cursor), H - B); ctx.stroke(); ctx.setLineDash([]);
  }
}
let chartsShown = "";
function drawCharts() {
  const h = ecg.history, cursor = ecg.replay ? ecg.replay.t_s : null, tEnd = ecg.replay ? ecg.replay.end_s : null;
  const key = `${h.t.length}|${h.t[h.t.length - 1]}|${cursor}|${tEnd}`;
  if (key === chartsShown) return;
  chartsShown = key;
  drawChart($("chart-coverage"), h.t, h.coverage, { ymax: 1, colour: "#2e9d4f", tick: (v) => v.toFixed(1), cursor, tEnd });
  drawChart($("chart-ec"), h.t, h.e_c, { colour: "#2462c9", tick: (v) => v.toPrecision(2), cursor, tEnd });
}

// ------------------------------------------------------------------ history, trails, events
function applyHistory(h, reset) {
  if (reset) { ecg.history = { t: [], coverage: [], e_c: [] }; ecg.trails = {}; }
  if (!h) return;
  const H = ecg.history;
  for (let i = 0; i < h.t.length; i++) { H.t.push(h.t[i]); H.coverage.push(h.coverage[i]); H.e_c.push(h.e_c[i]); }
  const keep = 20000;
  if (H.t.length > keep) for (const k of ["t", "coverage", "e_c"]) H[k] = H[k].slice(H[k].length - keep);
  if (h.trail) {
    const ids = ecg.scene.vehicles.map((v) => v.system_id);
    for (const row of h.trail) row.forEach((p, i) => {
      const list = (ecg.trails[ids[i]] || []).slice(-19);  // a new array: the map sees it changed
      if (p) list.push(p);
      ecg.trails[ids[i]] = list;
    });
  }
}
function eventText(e) {
  const skip = new Set(["t_s", "event", "system_id"]);
  if (e.event === "phase") return `${e.from} -> ${e.to}${e.reason ? ` (${e.reason})` : ""}`;
  if (e.event === "operator_command")
    return `${e.command}${e.accepted ? "" : " REFUSED"}: ${e.detail}${e.via ? ` [${e.via}]` : ""}`;
  return Object.entries(e).filter(([k]) => !skip.has(k))
    .map(([k, v]) => `${k}=${typeof v === "number" ? +v.toFixed(3) : typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
}
function applyEvents(list, reset) {
  const ol = $("events");
  if (reset) { ol.textContent = ""; ecg.events = []; }
  if (!list) return;
  for (const e of list) {
    ecg.events.push(e);
    const li = document.createElement("li");
    li.dataset.event = e.event;
    if (e.system_id !== undefined) li.dataset.systemId = e.system_id;
    if (/fail|lost|fault|violation|refused|rejected|crash/.test(e.event)) li.className = "bad";
    if (e.event.startsWith("operator")) li.className = "op";
    const t = document.createElement("span"); t.className = "t"; t.textContent = `${fmt(e.t_s, 1)}`;
    const k = document.createElement("span"); k.className = "k";
    k.textContent = `${e.system_id !== undefined ? `v${e.system_id} ` : ""}${e.event}`;
    li.append(t, k, eventText(e));
    li.title = JSON.stringify(e);
    ol.insertBefore(li, ol.firstChild);
  }
  while (ol.childNodes.length > MAX_EVENTS_SHOWN) ol.removeChild(ol.lastChild);
  if (ecg.events.length > 2 * MAX_EVENTS_SHOWN) ecg.events = ecg.events.slice(-MAX_EVENTS_SHOWN);
}

// ------------------------------------------------------------------ messages
function onMessage(msg) {
  if (msg.type !== "frame") return;
  if (msg.scene) {
    ecg.scene = msg.scene; ecg.mode = msg.mode; ecg.controls = msg.controls || null;
    $("mode").textContent = msg.mode === "replay" ? "replay" : "live";
    const sc = msg.scene;
    $("mission").textContent = `${sc.vehicles.length} vehicles, ${sc.field_count} in the field, law ${sc.law}, ${sc.handover} hand-over`;
    $("controls").hidden = !(msg.mode === "live" && ecg.controls && ecg.controls.available);
    $("replay").hidden = msg.mode !== "replay";
    document.querySelector("#vehicles tbody").textContent = "";
    countersShown = ""; chartsShown = ""; rowsShown = [];
    buildStatic();
  }
  if (msg.replay) { ecg.replay = msg.replay; drawReplayBar(msg.replay); }
  applyHistory(msg.history, msg.history_reset);
  if (msg.trails) ecg.trails = msg.trails;
  applyEvents(msg.events, msg.history_reset || msg.events_reset);
  const frame = msg.frame;
  ecg.frame = frame;
  if (document.hidden) { ecg.frames += 1; if (ws && ws.readyState === 1) ws.send(`{"ack":${ecg.frames}}`); return; }
  drawFrame(frame);
  drawHeader(frame);
  drawVehicles(frame);
  drawCharts();
  ecg.frames += 1;
  noteLatency(frame);
  // acknowledged once in the DOM: the server sends the next frame only then (one in flight)
  if (ws && ws.readyState === 1) ws.send(`{"ack":${ecg.frames}}`);
}
function noteLatency(frame) {
  const c = frame.clock || {};
  if (!c.speedup || !c.built_unix_s) return;
  const now = Date.now() / 1000;
  for (const v of frame.vehicles) {
    if (v.position_age_s === null || v.position_time_boot_ms === null) continue;
    if (ecg.shownTimeBoot[v.system_id] === v.position_time_boot_ms) continue;  // shown before
    ecg.shownTimeBoot[v.system_id] = v.position_time_boot_ms;
    ecg.latencies_ms.push((now - c.built_unix_s + v.position_age_s / c.speedup) * 1000);
  }
  if (ecg.latencies_ms.length > 50000) ecg.latencies_ms.splice(0, 10000);
}

let ws = null;
function connect() {
  const token = $("token").value;
  const q = token && !isLoopback ? `?token=${encodeURIComponent(token)}` : "";
  ws = new WebSocket(`ws://${location.host}/ws${q}`);
  const conn = $("conn");
  ws.onopen = () => { ecg.connected = true; conn.textContent = "connected"; conn.className = "badge ok"; };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => {
    ecg.connected = false;
    conn.textContent = "disconnected (retrying)"; conn.className = "badge bad";
    setTimeout(connect, 2000);
  };
}

// ------------------------------------------------------------------ controls
let pending = null;
function ask(text, body) {
  pending = body;
  $("confirm-text").textContent = text;
  $("confirm").hidden = false;
  $("confirm-ok").focus();
}
$("confirm-cancel").addEventListener("click", () => { pending = null; $("confirm").hidden = true; });
$("confirm-ok").addEventListener("click", async () => {
  const body = pending;
  pending = null;
  $("confirm").hidden = true;
  if (body) await send(body);
});
async function send(body) {
  const toast = $("toast");
  try {
    const r = await fetch("/api/command", { method: "POST", headers: { "Content-Type": "application/json",
      "X-ECG-Token": $("token").value }, body: JSON.stringify(body) });
    const data = await r.json();
    if (!r.ok) { toast.textContent = `refused (${r.status}): ${data.error}`; toast.className = "bad"; return; }
    toast.textContent = `${body.command}${body.system_id ? ` ${body.system_id}` : ""}: ${data.accepted ? "" : "not done: "}${data.detail}`;
    toast.className = data.accepted ? "ok" : "bad";
  } catch (err) {
    toast.textContent = `failed: ${err}`; toast.className = "bad";
  }
}
$("return-all").addEventListener("click", () => ask("Return every airborne vehicle to its base and end the mission?", { command: "return_all" }));
$("land-all").addEventListener("click", () => ask("Land every airborne vehicle where it is, now, and end the mission?", { command: "land_all" }));
$("hold").addEventListener("click", () => {
  const held = ecg.frame && ecg.frame.mission.launches_held;
  ask(held ? "Resume launches?" : "Hold every launch (the vehicles in the field go on)?",
    { command: held ? "resume_launches" : "hold_launches" });
});

// ------------------------------------------------------------------ replay bar
let sliding = false;
function drawReplayBar(r) {
  const slider = $("slider");
  slider.min = r.start_s; slider.max = r.end_s;
  if (!sliding) slider.value = r.t_s;
  $("replay-t").textContent = `${fmt(r.t_s, 1)} / ${fmt(r.end_s, 1)} s${r.running ? " (run still going)" : ""}`;
  $("play").innerHTML = r.playing ? "&#10074;&#10074;" : "&#9654;";
  const sel = $("replay-speed"), want = String(r.speed);
  if (sel.value !== want) {
    if (![...sel.options].some((o) => o.value === want)) sel.add(new Option(`${want}x`, want));
    sel.value = want;
  }
}
$("ctl-form").addEventListener("submit", (ev) => ev.preventDefault());
const tell = (msg) => { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); };
$("slider").addEventListener("input", () => { sliding = true; tell({ seek: Number($("slider").value) }); });
$("slider").addEventListener("change", () => { sliding = false; tell({ seek: Number($("slider").value) }); });
$("play").addEventListener("click", () => tell({ play: !(ecg.replay && ecg.replay.playing) }));
$("replay-speed").addEventListener("change", () => tell({ speed: Number($("replay-speed").value) }));

document.addEventListener("visibilitychange", () => {
  if (!document.hidden && ecg.frame) { drawFrame(ecg.frame); drawHeader(ecg.frame); drawVehicles(ecg.frame); drawCharts(); }
});
// redraw to scale whenever the map's box changes size (window, panes, legend)
new ResizeObserver(() => {
  const T = ecg.transform, el = $("map");
  if (ecg.scene && T && (el.clientWidth !== T.W || el.clientHeight !== T.H)) buildStatic();
}).observe($("map"));
connect();
