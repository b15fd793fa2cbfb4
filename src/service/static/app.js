// sved dashboard: one live session, drawn on plain canvases.
// Estimates arrive over the session's /subscribe WebSocket; drawing is
// throttled to one frame per animation frame, so 100+ estimates/s never
// freeze the page.
"use strict";

const MAX_POINTS = 6000;     // estimates kept per session (60 s at 100 Hz)
const TRAIL_EVERY = 50;      // one trail ellipse every this many estimates
const TRAIL_LEN = 12;
const COLORS = { truth: "#1f77b4", centre: "#d62728", bound: "#222", mmae: "#2ca02c", constant: "#1f77b4", ident: "#d62728" };

const $ = (id) => document.getElementById(id);
const state = { current: null, main: null, compare: null, lagged: 0, dirty: false };
// Tokens of the simulations this page started: with --read-access token a
// session is read with its token (ignored when reads are public).
const tokens = new Map();
const withToken = (id, path) =>
  tokens.has(id) ? `${path}${path.includes("?") ? "&" : "?"}token=${tokens.get(id)}` : path;

function newSeries(id) {
  return { id, t: [], th: [], thd: [], cth: [], cthd: [], lo0: [], hi0: [], lo1: [], hi1: [],
           m0: [], m1: [], probs: [], ka: [], kb: [], trail: [], last: null, count: 0, ws: null };
}

function push(s, e) {
  s.count += 1;
  s.last = e;
  const c = e.centre || [NaN, NaN];
  const b = e.bounds || [[NaN, NaN], [NaN, NaN]];
  const tr = e.truth || [NaN, NaN];
  const id = e.identification;
  const row = [
    [s.t, e.t], [s.th, tr[0]], [s.thd, tr[1]], [s.cth, c[0]], [s.cthd, c[1]],
    [s.lo0, b[0][0]], [s.hi0, b[0][1]], [s.lo1, b[1][0]], [s.hi1, b[1][1]],
    [s.m0, id ? id.mmae_centre[0] : NaN], [s.m1, id ? id.mmae_centre[1] : NaN],
    [s.probs, id ? id.probabilities : null], [s.ka, id ? id.k_alpha : NaN], [s.kb, id ? id.k_beta : NaN],
  ];
  for (const [arr, v] of row) {
    arr.push(v);
    if (arr.length > MAX_POINTS) arr.splice(0, arr.length - MAX_POINTS);
  }
  if (s.count % TRAIL_EVERY === 0 && e.shape && e.centre) {
    s.trail.push({ c: e.centre, shape: e.shape });
    if (s.trail.length > TRAIL_LEN) s.trail.shift();
  }
}

// ---------------------------------------------------------------- API

async function api(path, opts) {
  const r = await fetch(path, opts);
  if (r.status === 204) return null;
  const body = await r.json().catch(() => null);
  if (!r.ok) {
    const msg = body && body.error ? `${body.error.code}: ${body.error.message}` : `HTTP ${r.status}`;
    throw new Error(msg);
  }
  return body;
}

function say(text) { $("message").textContent = text || ""; }

async function loadSessions(select) {
  const body = await api("/v1/sessions");
  const list = Array.isArray(body) ? body : (body.sessions || []);
  const sel = $("session");
  sel.innerHTML = "";
  for (const s of list) {
    const o = document.createElement("option");
    o.value = s.id;
    o.textContent = `${s.label || s.kind} · ${s.id}${s.kind ? " (" + s.kind + ")" : ""}`;
    sel.appendChild(o);
  }
  const want = select || state.current || (list[0] && list[0].id);
  if (want && list.some((s) => s.id === want)) {
    sel.value = want;
    if (want !== state.current) open(want);
  }
  return list;
}

function subscribe(series) {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}${withToken(series.id, `/v1/sessions/${series.id}/subscribe`)}`);
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.lagged !== undefined) { state.lagged += msg.lagged; $("lagged").textContent = state.lagged; return; }
    if (msg.error) { say(`${msg.error.code}: ${msg.error.message}`); return; }
    const items = Array.isArray(msg) ? msg : [msg];
    for (const e of items) {
      if (series.last && e.t < series.last.t) continue; // already have it from history
      push(series, e);
    }
    state.dirty = true;
  };
  ws.onclose = () => { if (state.main === series || state.compare === series) say(`stream of ${series.id} closed`); };
  series.ws = ws;
}

async function backfill(series) {
  try {
    const body = await api(withToken(series.id, `/v1/sessions/${series.id}/estimates?limit=${MAX_POINTS}`));
    const list = Array.isArray(body) ? body : (body.estimates || []);
    for (const e of list) push(series, e);
    state.dirty = true;
  } catch (err) { say(String(err.message || err)); }
}

function close(series) { if (series && series.ws) { series.ws.onclose = null; series.ws.close(); } }

async function open(id, compareId) {
  close(state.main); close(state.compare);
  state.current = id;
  state.lagged = 0;
  $("lagged").textContent = "0";
  state.main = newSeries(id);
  state.compare = compareId ? newSeries(compareId) : null;
  $("cmp").textContent = "";
  await backfill(state.main);
  subscribe(state.main);
  if (state.compare) { await backfill(state.compare); subscribe(state.compare); }
  state.dirty = true;
}

function simulationBody(identification, seed) {
  const amp = parseFloat($("damp").value) || 0;
  const body = {
    mass: parseFloat($("mass").value),
    speed: parseFloat($("speed").value),
    duration: 60,
    identification,
    seed,
  };
  if (amp > 0) body.disturbance = { amplitude: amp, frequency: parseFloat($("dfreq").value) || 1 };
  return body;
}

async function startSimulation(identification, seed) {
  const s = await api("/v1/simulations", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(simulationBody(identification, seed)),
  });
  if (s && s.id && s.token) tokens.set(s.id, s.token);
  return s;
}

// ---------------------------------------------------------------- drawing

function surface(canvas) {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(10, Math.round(r.width)), h = Math.max(10, Math.round(r.height));
  if (canvas.width !== w * dpr || canvas.height !== h * dpr) { canvas.width = w * dpr; canvas.height = h * dpr; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  return { ctx, w, h };
}

function niceTicks(lo, hi, n) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => span / s <= n) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e4)) return v.toExponential(1);
  return String(+v.toPrecision(3));
}

function frame(ctx, w, h, xr, yr, pad) {
  const P = { l: pad.l, r: w - 8, t: 6, b: h - 20 };
  const X = (x) => P.l + (x - xr[0]) / (xr[1] - xr[0] || 1) * (P.r - P.l);
  const Y = (y) => P.b - (y - yr[0]) / (yr[1] - yr[0] || 1) * (P.b - P.t);
  ctx.strokeStyle = "#ccc"; ctx.fillStyle = "#666"; ctx.font = "11px system-ui, sans-serif"; ctx.lineWidth = 1;
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const v of niceTicks(yr[0], yr[1], 5)) {
    ctx.beginPath(); ctx.moveTo(P.l, Y(v)); ctx.lineTo(P.r, Y(v)); ctx.stroke(); ctx.fillText(fmt(v), P.l - 4, Y(v));
  }
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const v of niceTicks(xr[0], xr[1], 8)) ctx.fillText(fmt(v), X(v), P.b + 4);
  ctx.strokeStyle = "#999"; ctx.strokeRect(P.l, P.t, P.r - P.l, P.b - P.t);
  return { X, Y, P };
}

function range(arrays, from) {
  let lo = Infinity, hi = -Infinity;
  for (const a of arrays) for (let i = from; i < a.length; i++) { const v = a[i]; if (Number.isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } }
  if (!Number.isFinite(lo)) return [-1, 1];
  if (lo === hi) { lo -= 1e-6 + Math.abs(lo) * 0.1; hi += 1e-6 + Math.abs(hi) * 0.1; }
  const m = (hi - lo) * 0.06;
  return [lo - m, hi + m];
}

function lineChart(canvas, t, series) {
  const { ctx, w, h } = surface(canvas);
  if (t.length < 2) return;
  // Skip the first second so the initial transient does not flatten the rest.
  let from = 0;
  while (from < t.length - 2 && t[from] < t[0] + 1 && t[t.length - 1] - t[0] > 5) from++;
  const yr = range(series.map((s) => s.ys), from);
  const xr = [t[0], t[t.length - 1]];
  const { X, Y, P } = frame(ctx, w, h, xr, yr, { l: 52 });
  ctx.save(); ctx.beginPath(); ctx.rect(P.l, P.t, P.r - P.l, P.b - P.t); ctx.clip();
  const stride = Math.max(1, Math.floor(t.length / (P.r - P.l)));
  for (const s of series) {
    ctx.strokeStyle = s.color; ctx.lineWidth = s.width || 1.3; ctx.setLineDash(s.dash || []);
    ctx.beginPath();
    let pen = false;
    for (let i = 0; i < t.length; i += stride) {
      const v = s.ys[i];
      if (!Number.isFinite(v)) { pen = false; continue; }
      const x = X(t[i]), y = Y(Math.max(yr[0] - 1e9, Math.min(yr[1] + 1e9, v)));
      if (pen) ctx.lineTo(x, y); else { ctx.moveTo(x, y); pen = true; }
    }
    ctx.stroke();
  }
  ctx.restore(); ctx.setLineDash([]);
}

function ellipsePoints(c, E) {
  const l11 = Math.sqrt(Math.max(E[0][0], 0));
  const l21 = l11 > 0 ? E[1][0] / l11 : 0;
  const l22 = Math.sqrt(Math.max(E[1][1] - l21 * l21, 0));
  const pts = [];
  for (let k = 0; k <= 96; k++) {
    const s = (2 * Math.PI * k) / 96, a = Math.cos(s), b = Math.sin(s);
    pts.push([c[0] + l11 * a, c[1] + l21 * a + l22 * b]);
  }
  return pts;
}

function ellipseChart(canvas) {
  const { ctx, w, h } = surface(canvas);
  const sets = [];
  const m = state.main, c = state.compare;
  if (c) {
    // Compare mode: the run without identification in blue, with in red.
    const [withId, without] = m.last && m.last.identification ? [m, c] : [c, m];
    if (without.last && without.last.shape) sets.push({ s: without, color: COLORS.constant });
    if (withId.last && withId.last.shape) sets.push({ s: withId, color: COLORS.ident });
  } else if (m && m.last && m.last.shape) sets.push({ s: m, color: COLORS.ident });
  if (!sets.length) return;
  const curves = [];
  for (const { s, color } of sets) {
    s.trail.forEach((tr, i) => curves.push({ pts: ellipsePoints(tr.c, tr.shape), color, alpha: 0.12 + 0.4 * (i / TRAIL_LEN) }));
    curves.push({ pts: ellipsePoints(s.last.centre, s.last.shape), color, alpha: 1, width: 2 });
  }
  const xs = [], ys = [];
  for (const { s } of sets) {
    for (const p of ellipsePoints(s.last.centre, s.last.shape)) { xs.push(p[0]); ys.push(p[1]); }
  }
  const truth = m.last && m.last.truth;
  if (truth) { xs.push(truth[0]); ys.push(truth[1]); }
  const { X, Y, P } = frame(ctx, w, h, range([xs], 0), range([ys], 0), { l: 52 });
  ctx.save(); ctx.beginPath(); ctx.rect(P.l, P.t, P.r - P.l, P.b - P.t); ctx.clip();
  for (const cv of curves) {
    ctx.globalAlpha = cv.alpha; ctx.strokeStyle = cv.color; ctx.lineWidth = cv.width || 1;
    ctx.beginPath();
    cv.pts.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    ctx.stroke();
  }
  ctx.globalAlpha = 1;
  for (const { s, color } of sets) {
    ctx.fillStyle = color; ctx.beginPath(); ctx.arc(X(s.last.centre[0]), Y(s.last.centre[1]), 3, 0, 7); ctx.fill();
  }
  if (truth) { ctx.fillStyle = COLORS.truth; ctx.fillRect(X(truth[0]) - 3, Y(truth[1]) - 3, 6, 6); }
  ctx.restore();
  if (c && sets.length === 2) {
    const a0 = sets[0].s.last.volume, a1 = sets[1].s.last.volume;
    $("cmp").textContent = ` · area without ${fmt(a0)}, with ${fmt(a1)}, ratio ${fmt(a1 / a0)}`;
  }
}

function probabilityImage(canvas, s) {
  const { ctx, w, h } = surface(canvas);
  const rows = s.probs.filter((p) => p);
  if (!rows.length) { ctx.fillStyle = "#888"; ctx.fillText("identification is off for this session", 12, 20); return; }
  const k = rows[0].length, P = { l: 34, r: w - 8, t: 6, b: h - 20 };
  const cols = Math.min(rows.length, Math.floor(P.r - P.l));
  const cw = (P.r - P.l) / cols, ch = (P.b - P.t) / k;
  for (let j = 0; j < cols; j++) {
    const p = rows[Math.floor((j * rows.length) / cols)];
    for (let i = 0; i < k; i++) {
      const g = Math.round(255 * Math.sqrt(Math.min(1, Math.max(0, p[i]))));
      ctx.fillStyle = `rgb(${g},${g},${g})`;
      ctx.fillRect(P.l + j * cw, P.b - (i + 1) * ch, cw + 0.6, ch + 0.6);
    }
  }
  ctx.fillStyle = "#666"; ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (let i = 0; i < k; i += Math.max(1, Math.floor(k / 6))) ctx.fillText(String(i + 1), P.l - 4, P.b - (i + 0.5) * ch);
  const t = s.t.filter((_, i) => s.probs[i]);
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  const xr = [t[0], t[t.length - 1]];
  for (const v of niceTicks(xr[0], xr[1], 8)) ctx.fillText(fmt(v), P.l + (v - xr[0]) / (xr[1] - xr[0] || 1) * (P.r - P.l), P.b + 4);
}

function status(s) {
  const e = s && s.last;
  const badge = (id, ok) => { const el = $(id); el.className = "badge " + (ok ? "ok" : "bad"); el.textContent = (ok ? "" : "not ") + id; };
  if (!e) return;
  badge("realizable", e.realizable);
  badge("verifiable", e.verifiable);
  $("t").textContent = e.t.toFixed(2);
  $("count").textContent = String(s.count);
  $("centre").textContent = e.centre ? `(${e.centre[0].toFixed(4)}, ${e.centre[1].toFixed(4)})` : "unbounded";
  $("rho").textContent = e.rho == null ? "–" : e.rho.toFixed(4);
  $("area").textContent = e.volume == null ? "–" : e.volume.toPrecision(4);
  const id = e.identification;
  $("massest").textContent = id ? `${id.mass_mean.toFixed(1)} ± ${id.mass_std.toFixed(1)} kg [${id.mass_interval[0].toFixed(1)}, ${id.mass_interval[1].toFixed(1)}]` : "off";
}

function draw() {
  if (state.dirty && state.main) {
    state.dirty = false;
    const s = state.main;
    lineChart($("theta"), s.t, [
      { ys: s.lo0, color: COLORS.bound }, { ys: s.hi0, color: COLORS.bound },
      { ys: s.m0, color: COLORS.mmae }, { ys: s.th, color: COLORS.truth, width: 1.6 },
      { ys: s.cth, color: COLORS.centre, dash: [5, 3] },
    ]);
    lineChart($("thetadot"), s.t, [
      { ys: s.lo1, color: COLORS.bound }, { ys: s.hi1, color: COLORS.bound },
      { ys: s.m1, color: COLORS.mmae }, { ys: s.thd, color: COLORS.truth, width: 1.6 },
      { ys: s.cthd, color: COLORS.centre, dash: [5, 3] },
    ]);
    lineChart($("kalpha"), s.t, [{ ys: s.ka, color: "#6a3d9a", width: 1.6 }]);
    lineChart($("kbeta"), s.t, [{ ys: s.kb, color: "#b15928", width: 1.6 }]);
    probabilityImage($("probs"), s);
    ellipseChart($("ellipse"));
    status(s);
  }
  requestAnimationFrame(draw);
}

// ---------------------------------------------------------------- wiring

$("session").addEventListener("change", (ev) => open(ev.target.value));
$("refresh").addEventListener("click", () => loadSessions().catch((e) => say(e.message)));
$("simform").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  say("");
  try {
    const s = await startSimulation($("ident").checked, Math.floor(Math.random() * 1e9));
    await loadSessions(s.id);
  } catch (e) { say(e.message); }
});
$("compare").addEventListener("click", async () => {
  say("");
  try {
    const seed = Math.floor(Math.random() * 1e9);
    const a = await startSimulation(true, seed);
    const b = await startSimulation(false, seed);
    await open(a.id, b.id);
    await loadSessions(a.id);
  } catch (e) { say(e.message); }
});
window.addEventListener("resize", () => { state.dirty = true; });

loadSessions().catch((e) => say(e.message));
requestAnimationFrame(draw);
