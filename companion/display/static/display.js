// companion live display (docs/display.md). Plain SVG, no library, nothing fetched but this
// server's /events stream (and chart tiles when a tile URL is configured).
// Frames: {full, t, track[], params[], errors[], status[], own, pred, trials, model, health}.
// A full frame replaces the histories, a delta frame appends; every history is trimmed to
// the server's keep time and a hard count, so the page's memory stays flat.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";
const MAX_TRACK = 2000, MAX_PLOT = 1200, MAX_ERRORS = 3600, MAX_STATUS = 12, MAX_TILES = 64;
const TRIAL_COLOURS = ["#50e0a0", "#ffa040", "#60b0ff", "#ff6060", "#e0e060", "#c080ff", "#40e0e0", "#ffffff"];
const ERR_COLOURS = {30: "#7fd17f", 60: "#f4d35e", 120: "#ff6060"};
const EIG_COLOURS = ["#5ec8ff", "#ff40ff", "#f4d35e", "#7fd17f"];

const S = {
  ship: {name: "", length_m: 175, beam_m: 25, u0_mps: 7}, rollLimit: 20, tiles: "",
  keep: {track: 1800, plot: 1800}, paramSeries: [],
  track: [], params: [], errors: [], status: [],
  own: null, pred: null, trials: [], model: null, health: [], t: null,
  ref: null, headUp: false, zoomL: 8, dirty: false, lastFrame: 0, frames: 0,
};
const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------ geometry
// Flat-earth metres about a fixed reference (companion.core.geo.LocalFrame's radii).
function radii(lat0) {
  const a = 6378137.0, e2 = 6.69437999014e-3, s = Math.sin(lat0 * Math.PI / 180);
  const d = 1 - e2 * s * s;
  return {m: a * (1 - e2) / (d * Math.sqrt(d)), n: a / Math.sqrt(d)};
}
function setRef(lat, lon) {
  const r = radii(lat);
  S.ref = {lat, lon, m: r.m, ncos: r.n * Math.cos(lat * Math.PI / 180)};
}
// [east, -north] in metres: SVG's y grows down.
function xy(lat, lon) {
  const d2r = Math.PI / 180;
  let dlon = lon - S.ref.lon;
  dlon = ((dlon + 540) % 360) - 180;
  return [dlon * d2r * S.ref.ncos, -(lat - S.ref.lat) * d2r * S.ref.m];
}
const fin = (v) => typeof v === "number" && isFinite(v);
const pts = (list) => list.map((p) => p[0].toFixed(1) + "," + p[1].toFixed(1)).join(" ");

// ------------------------------------------------------------------ frames
function trimByTime(arr, keepS, maxN, tNow) {
  if (arr.length > maxN) arr.splice(0, arr.length - maxN);
  if (fin(tNow)) {
    let i = 0;
    while (i < arr.length && fin(arr[i][0]) && arr[i][0] < tNow - keepS) i++;
    if (i) arr.splice(0, i);
  }
}

function onFrame(f) {
  if (f.full) {
    S.ship = f.ship || S.ship;
    S.rollLimit = f.roll_limit_deg || S.rollLimit;
    S.tiles = f.tiles || "";
    S.keep = f.keep_s || S.keep;
    S.paramSeries = f.param_series || [];
    S.track = f.track.slice(); S.params = f.params.slice();
    S.errors = f.errors.slice(); S.status = f.status.slice();
    $("ship-name").textContent = S.ship.name + " (L " + S.ship.length_m + " m)";
  } else {
    S.track.push(...f.track); S.params.push(...f.params);
    S.errors.push(...f.errors); S.status.push(...f.status);
  }
  S.t = f.t;
  trimByTime(S.track, S.keep.track, MAX_TRACK, f.t);
  trimByTime(S.params, S.keep.plot, MAX_PLOT, f.t);
  trimByTime(S.errors, S.keep.plot, MAX_ERRORS, f.t);
  if (S.status.length > MAX_STATUS) S.status.splice(0, S.status.length - MAX_STATUS);
  S.own = f.own; S.pred = f.pred; S.trials = f.trials || []; S.model = f.model; S.health = f.health || [];
  S.frames++;
  S.lastFrame = performance.now();
  document.body.dataset.frames = String(S.frames);
  if (!S.dirty) { S.dirty = true; requestAnimationFrame(render); }
}

function connect() {
  const es = new EventSource("/events");
  es.onopen = () => { $("conn").textContent = "live"; $("conn").className = "up"; };
  es.onerror = () => { $("conn").textContent = "reconnecting"; $("conn").className = "down"; };
  es.onmessage = (ev) => {
    let f;
    try { f = JSON.parse(ev.data); } catch (e) { return; }
    onFrame(f);
  };
}

// ------------------------------------------------------------------ drawing
function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}

function viewWidthM() { return S.zoomL * S.ship.length_m; }

function render() {
  S.dirty = false;
  const own = S.own, pred = S.pred;
  const anchor = (own && fin(own.lat)) ? own : (pred && fin(pred.lat) ? pred : null);
  // the flat-earth frame follows the ship: re-anchored 20 km away (an hour at 20x sails far)
  if (anchor && (!S.ref || Math.hypot(...xy(anchor.lat, anchor.lon)) > 20000)) setRef(anchor.lat, anchor.lon);
  if (S.t !== null) $("clock").textContent = new Date(S.t * 1000).toISOString().substr(11, 8) + " UTC";
  drawPanels();
  if (!S.ref || !anchor) return;
  const c = xy(anchor.lat, anchor.lon);
  const hdg = own && fin(own.heading_deg) ? own.heading_deg : (pred ? pred.path[0][3] : 0);
  // viewBox in screen pixels (centre 0, 0): the overlay sits in the corners at any aspect
  const svg = $("map"), wPx = svg.clientWidth || 1000, hPx = svg.clientHeight || 1000;
  svg.setAttribute("viewBox", (-wPx / 2) + " " + (-hPx / 2) + " " + wPx + " " + hPx);
  const wM = viewWidthM(), k = Math.min(wPx, hPx) / wM;
  const rot = S.headUp ? -hdg : 0;
  $("world").setAttribute("transform",
    "rotate(" + rot.toFixed(2) + ") scale(" + k.toPrecision(6) + ") translate(" + (-c[0]).toFixed(2) + "," + (-c[1]).toFixed(2) + ")");
  const X = wPx / 2, Y = hPx / 2;
  $("north").setAttribute("transform", "translate(" + (X - 40) + "," + (-Y + 45) + ") rotate(" + rot.toFixed(2) + ")");
  $("current").setAttribute("transform", "translate(" + (-X + 80) + "," + (-Y + 80) + ")");
  $("scale").setAttribute("transform", "translate(" + (-X + 20) + "," + (Y - 25) + ")");
  $("legend").setAttribute("transform", "translate(" + (X - 230) + "," + (Y - 25) + ")");
  S.pxPerM = k;
  drawBackground(c, Math.max(wPx, hPx) / k, anchor.lat);
  drawTrack();
  drawPrediction(pred, wM);
  drawTrials(wM);
  drawShip(c, hdg);
  drawCurrent(pred, rot);
  drawScale(k);
}

function niceStep(span) {
  const raw = span / 8, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function drawBackground(c, wM, lat) {
  const g = $("grid"), tg = $("tiles");
  if (S.tiles) { g.replaceChildren(); drawTiles(tg, c, wM, lat); return; }
  tg.replaceChildren();
  const step = niceStep(wM), r = wM * 0.75;
  const x0 = Math.floor((c[0] - r) / step) * step, y0 = Math.floor((c[1] - r) / step) * step;
  const frag = document.createDocumentFragment();
  for (let x = x0; x <= c[0] + r; x += step) el("line", {x1: x, x2: x, y1: c[1] - r, y2: c[1] + r}, frag);
  for (let y = y0; y <= c[1] + r; y += step) el("line", {x1: c[0] - r, x2: c[0] + r, y1: y, y2: y}, frag);
  g.replaceChildren(frag);
  g.dataset.step = String(step);
}

// Web-Mercator tiles (256 px) about the view, drawn in the same metric frame.
function drawTiles(tg, c, wM, lat) {
  const mPerPx = 1 / S.pxPerM;
  let z = Math.round(Math.log2(156543.03 * Math.cos(lat * Math.PI / 180) / mPerPx));
  z = Math.max(0, Math.min(19, z));
  const n = Math.pow(2, z), d2r = Math.PI / 180;
  const tileOf = (la, lo) => [(lo + 180) / 360 * n,
    (1 - Math.log(Math.tan(la * d2r) + 1 / Math.cos(la * d2r)) / Math.PI) / 2 * n];
  const latOf = (ty) => Math.atan(Math.sinh(Math.PI * (1 - 2 * ty / n))) / d2r;
  const lonOf = (tx) => tx / n * 360 - 180;
  const r = wM * 0.75;
  const deg = r / S.ref.m / d2r, degLon = r / S.ref.ncos / d2r;
  const lat0 = S.ref.lat + (-c[1]) / S.ref.m / d2r, lon0 = S.ref.lon + c[0] / S.ref.ncos / d2r;
  const a = tileOf(lat0 + deg, lon0 - degLon), b = tileOf(lat0 - deg, lon0 + degLon);
  const want = new Map();
  for (let tx = Math.floor(a[0]); tx <= Math.floor(b[0]); tx++) {
    for (let ty = Math.floor(a[1]); ty <= Math.floor(b[1]); ty++) {
      if (want.size >= MAX_TILES || tx < 0 || ty < 0 || tx >= n || ty >= n) continue;
      want.set(z + "/" + tx + "/" + ty, [tx, ty]);
    }
  }
  for (const img of Array.from(tg.children)) if (!want.has(img.dataset.key)) img.remove();
  for (const [key, [tx, ty]] of want) {
    const nw = xy(latOf(ty), lonOf(tx)), se = xy(latOf(ty + 1), lonOf(tx + 1));
    let img = tg.querySelector('[data-key="' + key + '"]');
    if (!img) {
      img = el("image", {preserveAspectRatio: "none"}, tg);
      img.dataset.key = key;
      img.setAttribute("href", S.tiles.replace("{z}", z).replace("{x}", tx).replace("{y}", ty));
    }
    img.setAttribute("x", nw[0]); img.setAttribute("y", nw[1]);
    img.setAttribute("width", se[0] - nw[0]); img.setAttribute("height", se[1] - nw[1]);
  }
}

function drawTrack() {
  const p = [];
  for (const t of S.track) if (fin(t[1])) p.push(xy(t[1], t[2]));
  if (S.own && fin(S.own.lat)) p.push(xy(S.own.lat, S.own.lon));
  const e = $("track");
  e.setAttribute("points", pts(p));
  e.dataset.points = String(p.length);
}

function pathXY(path) { return path.filter((q) => fin(q[1])).map((q) => xy(q[1], q[2])); }

// Unit normal to the left of the path at point i (from its neighbours).
function normalAt(p, i) {
  const a = p[Math.max(0, i - 1)], b = p[Math.min(p.length - 1, i + 1)];
  const dx = b[0] - a[0], dy = b[1] - a[1], l = Math.hypot(dx, dy) || 1;
  return [dy / l, -dx / l];
}

function drawPrediction(pred, wM) {
  const path = $("path"), ticks = $("ticks"), end = $("endpt"), corr = $("corridor"), ends = $("corridor-ends");
  if (!pred || !pred.path || !pred.path.length) {
    path.setAttribute("points", ""); path.dataset.points = "0"; ticks.replaceChildren(); return;
  }
  const p = pathXY(pred.path);
  path.setAttribute("points", pts(p));
  path.dataset.points = String(p.length);
  path.dataset.t = String(pred.t);
  path.classList.toggle("invalid", !pred.valid);
  // ticks every 30 s of prediction time, across the path
  const tl = wM / 80, frag = document.createDocumentFragment();
  let nt = 0;
  pred.path.forEach((q, i) => {
    if (i === 0 || !fin(q[0]) || Math.abs(q[0] / 30 - Math.round(q[0] / 30)) > 1e-6 || i >= p.length) return;
    const nrm = normalAt(p, i);
    el("line", {x1: p[i][0] + nrm[0] * tl, y1: p[i][1] + nrm[1] * tl, x2: p[i][0] - nrm[0] * tl, y2: p[i][1] - nrm[1] * tl}, frag);
    nt++;
  });
  ticks.replaceChildren(frag);
  ticks.dataset.count = String(nt);
  const last = p[p.length - 1];
  end.setAttribute("cx", last[0]); end.setAttribute("cy", last[1]); end.setAttribute("r", wM / 100);
  // uncertainty corridor: cross-track band, along-track ellipses at the 30 s ticks and the end
  const cw = pred.corridor;
  if (cw && cw.length === pred.path.length) {
    const left = [], right = [], efrag = document.createDocumentFragment();
    p.forEach((q, i) => {
      const w = fin(cw[i][0]) ? cw[i][0] : 0, nrm = normalAt(p, i);
      left.push([q[0] + nrm[0] * w, q[1] + nrm[1] * w]);
      right.push([q[0] - nrm[0] * w, q[1] - nrm[1] * w]);
      const tq = pred.path[i][0];
      if (i > 0 && fin(cw[i][1]) && (Math.abs(tq / 30 - Math.round(tq / 30)) < 1e-6 || i === p.length - 1)) {
        const ang = Math.atan2(-nrm[0], nrm[1]) * 180 / Math.PI;   // along-track direction
        el("ellipse", {cx: q[0], cy: q[1], rx: Math.max(cw[i][1], 0.1), ry: Math.max(w, 0.1),
          transform: "rotate(" + ang.toFixed(1) + " " + q[0].toFixed(1) + " " + q[1].toFixed(1) + ")"}, efrag);
      }
    });
    corr.setAttribute("points", pts(left.concat(right.reverse())));
    corr.dataset.points = String(left.length);
    ends.replaceChildren(efrag);
  } else {
    corr.setAttribute("points", ""); corr.dataset.points = "0"; ends.replaceChildren();
  }
  const ctrv = $("ctrv");
  if (pred.ctrv) {
    const cp = pred.ctrv.filter((q) => fin(q[0])).map((q) => xy(q[0], q[1]));
    ctrv.setAttribute("points", pts(cp)); ctrv.dataset.points = String(cp.length);
  } else { ctrv.setAttribute("points", ""); ctrv.dataset.points = "0"; }
}

function drawTrials(wM) {
  const g = $("trials"), lg = $("legend"), frag = document.createDocumentFragment(), lfrag = document.createDocumentFragment();
  S.trials.forEach((tr, i) => {
    const col = TRIAL_COLOURS[i % TRIAL_COLOURS.length];
    const e = el("polyline", {points: pts(pathXY(tr.path)), stroke: col}, frag);
    e.dataset.label = tr.label; e.dataset.points = String(tr.path.length);
    const t = el("text", {x: 0, y: -22 * i, fill: col}, lfrag);
    t.textContent = "-- " + tr.label;
  });
  g.replaceChildren(frag);
  g.dataset.count = String(S.trials.length);
  lg.replaceChildren(lfrag);
}

function drawShip(c, hdg) {
  const L = S.ship.length_m, B = S.ship.beam_m, h = hdg * Math.PI / 180;
  const body = [[L / 2, 0], [L / 2 - B, B / 2], [-L / 2, B / 2], [-L / 2, -B / 2], [L / 2 - B, -B / 2]];
  const p = body.map(([x, y]) => [c[0] + x * Math.sin(h) + y * Math.cos(h), c[1] - (x * Math.cos(h) - y * Math.sin(h))]);
  $("ship").setAttribute("points", pts(p));
}

function drawCurrent(pred, rot) {
  const arrow = $("cur-arrow"), txt = $("cur-text");
  if (!pred || !fin(pred.current_set_deg) || !fin(pred.current_drift_kn)) {
    arrow.setAttribute("x2", 0); arrow.setAttribute("y2", 0); txt.textContent = "current -"; return;
  }
  const a = (pred.current_set_deg + rot) * Math.PI / 180, len = Math.min(60, 15 + 20 * pred.current_drift_kn);
  arrow.setAttribute("x2", (len * Math.sin(a)).toFixed(1)); arrow.setAttribute("y2", (-len * Math.cos(a)).toFixed(1));
  txt.textContent = "current " + pred.current_set_deg.toFixed(0) + "\u00b0 " + pred.current_drift_kn.toFixed(1) + " kn";
}

function drawScale(pxPerM) {
  const step = niceStep(200 / pxPerM * 8 / 2);   // a bar of 50-200 px
  $("scale").querySelector("line").setAttribute("x2", (step * pxPerM).toFixed(1));
  $("scale-text").textContent = step >= 1000 ? (step / 1000) + " km" : step + " m";
}

// ------------------------------------------------------------------ panels
function drawPanels() {
  const pred = S.pred, m = S.model;
  const info = $("pred-info"), ms = $("model-state");
  if (pred) {
    info.textContent = (pred.valid ? "valid" : "NOT VALID") + " \u00b7 " + pred.model +
      (pred.model === "model" ? " (identified)" : " (fallback)") + " \u00b7 end heading " +
      (fin(pred.end_heading_deg) ? pred.end_heading_deg.toFixed(0) + "\u00b0" : "-") +
      (fin(pred.corridor_p) && pred.corridor ? " \u00b7 " + (100 * pred.corridor_p).toFixed(0) + " % corridor" : "") +
      (pred.null_zone ? " \u00b7 null zone (straight line)" : "");
    info.dataset.t = String(pred.t);
    info.dataset.valid = String(pred.valid);
    info.classList.toggle("invalid", !pred.valid);
    $("horizon").textContent = fin(pred.horizon_s) ? pred.horizon_s.toFixed(0) : "-";
  }
  if (m) {
    ms.textContent = "model: " + m.status + " \u00b7 " + (m.converged ? "converged" : "not converged") +
      " \u00b7 " + (m.usable ? "usable" : "not usable") + (m.fallback ? " \u00b7 fallback " + m.predictor : "");
    ms.dataset.usable = String(m.usable); ms.dataset.converged = String(m.converged);
    ms.dataset.fallback = String(m.fallback);
    $("model-structure").textContent = m.structure || "";
  }
  drawRoll(pred);
  drawHealth();
  drawStatus();
  drawPlots();
}

function drawRoll(pred) {
  const lim = S.rollLimit, full = Math.max(lim * 1.5, 1);
  const sc = 140 / full;
  for (const [side, sign] of [["port", -1], ["stbd", 1]]) {
    const v = pred ? pred["max_roll_" + side + "_deg"] : null;
    const bar = $("roll-bar-" + side), txt = $("roll-" + side);
    const w = fin(v) ? Math.min(v, full) * sc : 0;
    bar.setAttribute("x", sign < 0 ? 150 - w : 150); bar.setAttribute("width", w);
    bar.classList.toggle("over", fin(v) && v > lim);
    txt.dataset.value = fin(v) ? String(v) : "";
    const iv = pred ? pred["max_roll_" + side + "_iv_deg"] : null;
    txt.textContent = (side === "port" ? "P " : "S ") + (fin(v) ? v.toFixed(1) + "\u00b0" : "-") +
      (iv && fin(iv[0]) && fin(iv[1]) ? " (" + iv[0].toFixed(0) + "-" + iv[1].toFixed(0) + ")" : "");
    const lx = 150 + sign * lim * sc;
    $("roll-lim-" + side).setAttribute("x1", lx); $("roll-lim-" + side).setAttribute("x2", lx);
  }
  $("roll-limit").textContent = "limit " + lim.toFixed(0) + "\u00b0";
}

function drawHealth() {
  const ul = $("health");
  const frag = document.createDocumentFragment();
  for (const [name, ok, lostS] of S.health) {
    const li = document.createElement("li");
    li.className = ok ? "ok" : "lost"; li.dataset.sensor = name;
    li.textContent = name;
    const sp = document.createElement("span");
    sp.textContent = ok ? "ok" : "lost" + (fin(lostS) ? " " + lostS.toFixed(0) + " s" : "");
    li.appendChild(sp); frag.appendChild(li);
  }
  ul.replaceChildren(frag);
}

function drawStatus() {
  const ul = $("status-log"), frag = document.createDocumentFragment();
  for (let i = S.status.length - 1; i >= 0; i--) {
    const [t, text, warn] = S.status[i];
    const li = document.createElement("li");
    li.className = warn ? "warn" : "";
    li.textContent = (fin(t) ? new Date(t * 1000).toISOString().substr(11, 8) + " " : "") + text;
    frag.appendChild(li);
  }
  ul.replaceChildren(frag);
}

// One small line plot: series [{colour, pts: [[t, v]]}] over the last keep seconds.
function linePlot(svg, series, label) {
  const frag = document.createDocumentFragment();
  // y range from the 2nd..98th percentile: a young model's wild first values must not
  // flatten the curve a user watches settle (points beyond are clipped to the frame)
  const vals = [];
  let t1 = -Infinity, tFirst = Infinity;
  for (const s of series) for (const [t, v] of s.pts) { if (fin(v)) vals.push(v); if (fin(t)) { t1 = Math.max(t1, t); tFirst = Math.min(tFirst, t); } }
  if (!vals.length) { svg.replaceChildren(); svg.dataset.points = "0"; return; }
  vals.sort((a, b) => a - b);
  let lo = vals[Math.floor(0.02 * (vals.length - 1))], hi = vals[Math.ceil(0.98 * (vals.length - 1))];
  if (hi - lo < 1e-9) { hi += 1e-3; lo -= 1e-3; }
  const pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
  const t0 = Math.max(tFirst, t1 - S.keep.plot), X = (t) => 30 + (t - t0) / (t1 - t0 || 1) * 266;
  const Y = (v) => 84 - (Math.min(hi, Math.max(lo, v)) - lo) / (hi - lo) * 76;
  el("line", {x1: 30, x2: 296, y1: Y(lo), y2: Y(lo)}, frag); el("line", {x1: 30, x2: 296, y1: Y(hi), y2: Y(hi)}, frag);
  el("text", {x: 1, y: Y(hi) + 3}, frag).textContent = hi.toPrecision(3);
  el("text", {x: 1, y: Y(lo) + 3}, frag).textContent = lo.toPrecision(3);
  let n = 0;
  series.forEach((s, i) => {
    const p = s.pts.filter(([t, v]) => fin(t) && fin(v) && t >= t0).map(([t, v]) => [X(t), Y(v)]);
    n += p.length;
    el("polyline", {points: pts(p), stroke: s.colour}, frag);
    el("text", {x: 40 + 52 * i, y: 8, fill: s.colour}, frag).textContent = s.name;
  });
  svg.replaceChildren(frag);
  svg.dataset.points = String(n);
}

function drawPlots() {
  const idx = (name) => 1 + S.paramSeries.indexOf(name);
  const eig = [];
  for (let k = 1; k <= 4; k++) {
    const j = idx("eig" + k + "_re");
    if (j > 0) eig.push({name: "\u03bb" + k, colour: EIG_COLOURS[k - 1], pts: S.params.map((r) => [r[0], r[j]])});
  }
  linePlot($("plot-eig"), eig);
  const L = S.ship.length_m, U = S.ship.u0_mps, jk = idx("K_nomoto_1ps"), jt = idx("T_nomoto_s");
  const nom = [];
  if (jk > 0) nom.push({name: "K'", colour: "#5ec8ff", pts: S.params.map((r) => [r[0], fin(r[jk]) ? r[jk] * L / U : null])});
  if (jt > 0) nom.push({name: "T'", colour: "#f4d35e", pts: S.params.map((r) => [r[0], fin(r[jt]) ? r[jt] * U / L : null])});
  linePlot($("plot-nomoto"), nom);
  const errs = [30, 60, 120].map((off) => ({name: off + " s", colour: ERR_COLOURS[off],
    pts: S.errors.filter((e) => e[1] === off).map((e) => [e[0], e[2]])}));
  linePlot($("plot-error"), errs);
}

// ------------------------------------------------------------------ controls
$("orient").addEventListener("click", () => {
  S.headUp = !S.headUp;
  const b = $("orient");
  b.textContent = S.headUp ? "Head up" : "North up"; b.dataset.mode = S.headUp ? "head" : "north";
  render();
});
$("zoom").addEventListener("change", (e) => { S.zoomL = Number(e.target.value) || 8; render(); });
setInterval(() => {
  if (S.lastFrame && performance.now() - S.lastFrame > 5000 && $("conn").className === "up") {
    $("conn").textContent = "no data"; $("conn").className = "stale";
  } else if (S.lastFrame && performance.now() - S.lastFrame <= 5000 && $("conn").className === "stale") {
    $("conn").textContent = "live"; $("conn").className = "up";
  }
}, 1000);
connect();
