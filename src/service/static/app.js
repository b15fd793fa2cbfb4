// sved dashboard: one live session (or two, compared), drawn on plain canvases.
// The page reads the session's model (GET /v1/sessions/{id}) to learn what to
// show: its states, the identified parameter's name and grid, the uncertain
// terms. It builds one panel per thing, then reads estimates over the
// session's /subscribe WebSocket, only the fields it draws (?fields=). Each
// estimate has its seq: a dropped socket is reopened after the last seq
// received (?since_seq=&epoch=), so no point is missed or drawn twice; a
// revised estimate (a late sample came within the session's reorder window)
// replaces the point of the seq it revises. Drawing is throttled to one frame
// per animation frame, so 100+ estimates/s never freeze the page. A reset of
// the session (its Reset button, or anyone's POST .../reset) is marked on the
// time plots; a session with diagnostics gets a plot of the budget share.
"use strict";

const MAX_POINTS = 6000;     // estimates kept per session (60 s at 100 Hz)
const TRIM_SLACK = 500;      // trimmed this many at a time, not one per estimate
const TRAIL_EVERY = 50;      // one trail ellipse every this many estimates
const TRAIL_LEN = 12;
const MAX_STATE_PANELS = 4;  // beyond this many states, a chooser of which to show
const POLL_MS = 1000;        // the session's own counters are read this often
const DEFAULT_FORGETTING = 0.1; // what the server gives a simulation whose model sets none
const HTS_MASSES = [50, 55, 60, 65, 70, 75, 80, 85, 90, 95, 100]; // the HTS's default grid, kg
const HTS_NOISE = [0.002, 0.01];  // the HTS simulator's default noise sd (rad, rad/s)
const MIN_VARIANCE = 1e-10;  // the server's floor on a matched MMAE noise variance
// The estimates' fields the page uses (not p, axes, semi_axes): ?fields= of its reads.
const FIELDS = ["seq", "revises", "t", "centre", "rho", "shape", "bounds", "volume", "realizable",
  "verifiable", "identification", "gated", "diagnostics", "truth"].join(",");
const RECONNECT_MS = [250, 500, 1000, 2000, 4000]; // waits before reopening a dropped socket
const FONT_PX = 11;
const FONT = `${FONT_PX}px system-ui, sans-serif`;
const COLORS = {
  truth: "#1f77b4", centre: "#d62728", bound: "#222", mmae: "#2ca02c",
  withId: "#d62728", withoutId: "#9467bd", param: "#6a3d9a",
  band: "rgba(106, 61, 154, 0.18)", term: "#b15928", missing: "#f2b8b5",
  share: "#00838f", gate: "#c62828", gated: "#c62828", reset: "#ff7f0e", model: "#8c564b",
};

const $ = (id) => document.getElementById(id);
const state = {
  current: null,   // id of the open session
  view: null,      // what its model has to show (describeModel)
  info: null,      // its last GET /v1/sessions/{id}
  main: null,      // its estimates (newSeries)
  compare: null,   // compare mode: the run without identification
  panels: [],      // the plots of the view: {fig, canvas, draw}
  pair: [0, 1],    // the states the set is projected on
  generation: 0,   // bumped by each open(): answers for an older one are dropped
  lagged: 0,
  dirty: false,
  polling: false,
};
// Tokens of the simulations this page started: with --read-access token a
// session is read with its token (ignored when reads are public).
const tokens = new Map();
// True parameters of the parametric simulations this page started (the
// session does not tell its theta).
const truths = new Map();
const examples = new Map(); // example name -> its model JSON, fetched on first use
// Resets and model changes seen on each session's subscription, for this
// page's life: {t, kind: "reset" | "model"}, marked on the time plots.
const marks = new Map();
const withToken = (id, path) =>
  tokens.has(id) ? `${path}${path.includes("?") ? "&" : "?"}token=${tokens.get(id)}` : path;

// ---------------------------------------------------------------- formatting

function fmtTime(t) { return Number.isFinite(t) ? t.toFixed(2) : "–"; }

// A number to `p` significant digits; exponent form when very large or small.
function fmtNum(v, p = 4) {
  if (!Number.isFinite(v)) return "–";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(p - 1);
  return String(+v.toPrecision(p));
}

// Labels for grid values: each to 4 significant digits, all with the same
// number of decimals (0.5 ... 1.0 ... 1.5), more digits if two would be the same.
function gridLabels(grid) {
  const decimals = (v) => (String(+v.toPrecision(4)).split(".")[1] || "").length;
  for (let d = Math.max(...grid.map(decimals)); ; d++) {
    const labels = grid.map((v) => v.toFixed(d));
    if (new Set(labels).size === labels.length || d >= 15) return labels;
  }
}

const axisName = (q) => (q.unit ? `${q.name} (${q.unit})` : q.name);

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

// ---------------------------------------------------------------- the model's view

// Term k of a parametric model (a-terms first, then b2-terms), named by its
// matrix's entry when it has a single one: "A[2,1]".
function termName(matrixName, term, k) {
  const nz = [];
  term.matrix.forEach((row, i) => row.forEach((v, j) => { if (v !== 0) nz.push([i + 1, j + 1]); }));
  return nz.length === 1 ? `${matrixName}[${nz[0][0]},${nz[0][1]}]` : `${matrixName} term ${k + 1}`;
}

function htsView(m, info) {
  const id = m.identification;
  return {
    n: 2,
    states: [{ name: "θ", unit: "rad" }, { name: "θ̇", unit: "rad/s" }],
    param: id ? { name: "rider mass", unit: "kg", grid: id.masses || HTS_MASSES } : null,
    terms: id ? [
      { name: "k_α", unit: "1/s²", what: "bound on the uncertainty of α" },
      { name: "k_β", unit: "1/(kg m)", what: "bound on the uncertainty of β" },
    ] : [],
    truth: info.simulation ? info.simulation.mass : undefined,
  };
}

function linearView(m, info, n) {
  const p = m.parameter;
  const terms = [
    ...(m.a_terms || []).map((t, k) => termName("A", t, k)),
    ...(m.b2_terms || []).map((t, k) => termName("B2", t, k)),
  ].map((name, k) => ({ name: `h${k + 1}`, unit: "", what: `half-width of the coefficient of ${name}` }));
  const identified = m.kind === "parametric" && p && m.identification;
  return {
    n,
    states: Array.from({ length: n }, (_, i) => ({ name: `x${i + 1}`, unit: "" })),
    param: identified ? { name: p.name || "θ", unit: "", grid: p.grid } : null,
    terms: identified ? terms : [],
    truth: truths.get(info.id),
  };
}

// What a session's model has to show: its states (names, units), the
// identified parameter (name, unit, grid) and the terms whose uncertainty
// bounds identification narrows; `truth` is the true parameter if known.
function describeModel(info) {
  const m = info.model || {};
  const latest = info.latest && info.latest.centre;
  const n = Array.isArray(m.a) ? m.a.length : (latest ? latest.length : 1);
  const view = m.kind === "hts" ? htsView(m, info) : linearView(m, info, n);
  // Diagnostics (a session created with them): the budget share's plot; the
  // model's outlier gate, if any, is its threshold.
  view.diagnostics = info.diagnostics === true;
  view.gate = m.gate && Number.isFinite(m.gate.budget_share) ? m.gate.budget_share : null;
  return view;
}

// The identification outputs of an estimate, the same for both kinds.
function identified(e) {
  const id = e.identification;
  if (!id) return null;
  if (id.mass_mean !== undefined) {
    return { probabilities: id.probabilities, mean: id.mass_mean, std: id.mass_std, interval: id.mass_interval,
             halfWidths: [id.k_alpha, id.k_beta], mmae: id.mmae_centre };
  }
  return { probabilities: id.probabilities, mean: id.parameter_mean, std: id.parameter_std,
           interval: id.parameter_interval, halfWidths: id.half_widths, mmae: id.mmae_centre };
}

// ---------------------------------------------------------------- estimates

// A session's estimates as the page holds them, in time order; lastSeq: the
// seq of the last estimate received (the subscription reopens after it),
// epoch: the session's epoch those seqs are of.
function newSeries(id, epoch) {
  return { id, epoch: epoch || null, est: [], trail: [], last: null, received: 0, ws: null,
           lastSeq: null, revised: 0, reconnects: 0, retries: 0, timer: null };
}

// One estimate of the session, from the history or the socket: each seq is
// taken once; a revision replaces the point of the seq it revises (it has
// its t); any other goes in its place by t (a late sample's, before later ones).
function accept(s, e) {
  if (Number.isInteger(e.seq)) {
    if (s.lastSeq !== null && e.seq <= s.lastSeq) return; // had it already
    s.lastSeq = e.seq;
  }
  if (Number.isInteger(e.revises)) {
    for (let k = s.est.length - 1; k >= 0 && s.est[k].t >= e.t; k--) {
      if (s.est[k].seq === e.revises) {
        s.est[k] = slim(e);
        s.revised += 1;
        s.last = s.est[s.est.length - 1];
        return;
      }
    }
  }
  push(s, e);
}

// What the plots read of an estimate, the rest dropped (the rows stay small).
function slim(e) {
  e.ident = identified(e);
  const d = e.diagnostics;
  e.share = d && Number.isFinite(d.budget_share) ? d.budget_share : null;
  delete e.p; delete e.axes; delete e.identification; delete e.diagnostics;
  return e;
}

function push(s, e) {
  s.received += 1;
  slim(e);
  let k = s.est.length;
  while (k > 0 && s.est[k - 1].t > e.t) k--;
  if (k === s.est.length) s.est.push(e); else s.est.splice(k, 0, e);
  s.last = s.est[s.est.length - 1];
  if (s.est.length > MAX_POINTS + TRIM_SLACK) s.est.splice(0, s.est.length - MAX_POINTS);
  if (s.received % TRAIL_EVERY === 0 && e.shape && e.centre) {
    s.trail.push({ c: e.centre, shape: e.shape });
    if (s.trail.length > TRAIL_LEN) s.trail.shift();
  }
}

// ---------------------------------------------------------------- sessions and streams

async function loadSessions(select) {
  const body = await api("/v1/sessions");
  const list = Array.isArray(body) ? body : (body.sessions || []);
  const sel = $("session");
  sel.innerHTML = "";
  for (const s of list) {
    const o = document.createElement("option");
    o.value = s.id;
    const kind = s.model && s.model.kind ? `, ${s.model.kind}` : "";
    o.textContent = `${s.label || s.kind} · ${s.id} (${s.kind}${kind})`;
    sel.appendChild(o);
  }
  // The session asked for, else the open one, else the page address's, else the first.
  const asked = [select, state.current, new URLSearchParams(location.search).get("session"), list[0] && list[0].id];
  const want = asked.find((id) => id && list.some((s) => s.id === id));
  if (want) {
    sel.value = want;
    if (want !== state.current) open(want);
  }
  return list;
}

const live = (series) => state.main === series || state.compare === series;

function lost(n) { state.lagged += n; $("lagged").textContent = state.lagged; }

// The subscriber socket, after the last seq received (what the history holds
// after it first), or live when the page has none.
function subscribe(series) {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  let query = `fields=${FIELDS}`;
  if (series.lastSeq !== null) {
    query += `&since_seq=${series.lastSeq}`;
    if (series.epoch) query += `&epoch=${encodeURIComponent(series.epoch)}`;
  }
  const ws = new WebSocket(`${proto}://${location.host}${withToken(series.id, `/v1/sessions/${series.id}/subscribe?${query}`)}`);
  ws.onopen = () => {
    series.retries = 0;
    if ($("message").textContent.startsWith(`stream of ${series.id}`)) say("");
  };
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.lagged !== undefined) { lost(msg.lagged); return; }
    // The history no longer held what came after the last seq: those are lost; on from next.
    if (msg.gap) {
      lost(msg.gap.missed);
      series.lastSeq = msg.gap.next - 1;
      if (msg.gap.epoch) series.epoch = msg.gap.epoch;
      return;
    }
    if (msg.error) { say(`${msg.error.code}: ${msg.error.message}`); return; }
    // A reset or a model change: marked, with the estimate as the estimator now stands.
    if (msg.event !== undefined) { controlEvent(series, msg); return; }
    for (const e of Array.isArray(msg) ? msg : [msg]) accept(series, e);
    state.dirty = true;
  };
  ws.onclose = (ev) => {
    if (series.ws !== ws) return;
    series.ws = null;
    if (!live(series)) return;
    // 1000: the session was deleted. Anything else (a dropped connection, a
    // server restart): reopened after the last seq received.
    if (ev.code === 1000) say(`stream of ${series.id} closed`);
    else reconnectLater(series);
  };
  series.ws = ws;
}

function reconnectLater(series) {
  const wait = RECONNECT_MS[Math.min(series.retries, RECONNECT_MS.length - 1)];
  series.retries += 1;
  say(`stream of ${series.id} lost: reconnecting`);
  series.timer = setTimeout(() => reconnect(series), wait);
}

// Reads the session first: gone, the page stops; another epoch (its history
// was lost), the seqs held are not its own: on from what it holds.
async function reconnect(series) {
  series.timer = null;
  if (!live(series)) return;
  try {
    const info = await api(withToken(series.id, `/v1/sessions/${series.id}`));
    if (info.epoch && series.epoch && info.epoch !== series.epoch) series.lastSeq = 0;
    if (info.epoch) series.epoch = info.epoch;
  } catch (e) {
    if (/not_found/.test(e.message)) { say(`session ${series.id} is gone`); return; }
    if (live(series)) reconnectLater(series);
    return;
  }
  if (!live(series)) return;
  series.reconnects += 1;
  subscribe(series);
}

// A {"event": "reset" | "model", "t", "estimate"} frame: a mark at t on the
// time plots; the set's trail starts again (the earlier sets are not this
// estimator's). A model change may change what there is to show (states,
// the parameter's grid): the open session is read and drawn again.
function controlEvent(series, msg) {
  const kind = msg.event === "model" ? "model" : "reset";
  if (!marks.has(series.id)) marks.set(series.id, []);
  marks.get(series.id).push({ t: msg.t, kind });
  if (kind === "reset" || msg.reset) series.trail = [];
  if (kind === "model" && series === state.main) {
    open(series.id, state.compare ? state.compare.id : undefined);
    return;
  }
  if (msg.estimate && !(series.last && msg.estimate.t < series.last.t)) accept(series, msg.estimate);
  state.dirty = true;
}

// The session's recent estimates from its history; the subscription then
// starts after the last of them (after 0 when there is none yet).
async function backfill(series, generation) {
  const body = await api(withToken(series.id, `/v1/sessions/${series.id}/estimates?limit=${MAX_POINTS}&fields=${FIELDS}`));
  if (generation !== state.generation) return;
  const list = Array.isArray(body) ? body : (body.estimates || []);
  for (const e of list) accept(series, e);
  if (series.lastSeq === null) series.lastSeq = 0;
  state.dirty = true;
}

function close(series) {
  if (!series) return;
  if (series.timer) { clearTimeout(series.timer); series.timer = null; }
  if (series.ws) { series.ws.onclose = null; series.ws.close(); series.ws = null; }
}

// Reads the open session's own counters (samples processed, status): the
// estimates the page received can be fewer (history, lag).
async function poll() {
  const id = state.current;
  if (!id || state.polling) return;
  state.polling = true;
  try {
    const info = await api(withToken(id, `/v1/sessions/${id}`));
    if (id === state.current) { state.info = info; state.dirty = true; }
  } catch (e) {
    if (id === state.current) say(`session ${id}: ${e.message}`);
  } finally { state.polling = false; }
}

async function open(id, compareId) {
  const generation = ++state.generation;
  close(state.main); close(state.compare);
  state.current = id;
  state.info = null;
  state.lagged = 0;
  $("lagged").textContent = "0";
  // The token field is for a session this page did not start, and for that one only.
  $("token").value = "";
  $("token").hidden = tokens.has(id);
  history.replaceState(null, "", `?session=${encodeURIComponent(id)}`);
  try {
    const info = await api(withToken(id, `/v1/sessions/${id}`));
    if (generation !== state.generation) return;
    const other = compareId ? await api(withToken(compareId, `/v1/sessions/${compareId}`)) : null;
    if (generation !== state.generation) return;
    state.info = info;
    state.view = describeModel(info);
    state.main = newSeries(id, info.epoch);
    state.compare = other ? newSeries(compareId, other.epoch) : null;
    buildPanels(state.view);
    await backfill(state.main, generation);
    if (generation !== state.generation) return;
    subscribe(state.main);
    if (state.compare) { await backfill(state.compare, generation); subscribe(state.compare); }
  } catch (e) { say(e.message); }
  state.dirty = true;
}

// ---------------------------------------------------------------- the simulation form

const form = $("simform");
const chosenModel = () => examples.get($("model").value) || null; // null: the built-in HTS

async function loadExamples() {
  const list = await api("/v1/examples");
  for (const ex of list) {
    const o = document.createElement("option");
    o.value = ex.name;
    o.textContent = `${ex.name} (${ex.kind})`;
    o.title = ex.description || "";
    $("model").appendChild(o);
  }
}

const rootDiagonal = (m) => m.map((row, i) => Math.sqrt(row[i]));
const listText = (v) => v.map((x) => fmtNum(x)).join(", ");

// The form's fields for the chosen model: which show, and their defaults
// (the noise the model's identification expects, its own forgetting).
function fitForm(m) {
  const kind = m ? m.kind : "hts";
  form.dataset.kind = kind;
  form.dataset.ident = !m || m.identification ? "yes" : "no";
  const id = m && m.identification;
  if (kind === "hts") {
    $("noise").value = listText(HTS_NOISE);
  } else {
    const outputs = m.c.length;
    $("noise").value = listText(id && id.measurement_noise ? rootDiagonal(id.measurement_noise) : Array(outputs).fill(0.01));
    $("pnoise").value = listText(id && id.process_noise ? rootDiagonal(id.process_noise) : Array(m.b1.length ? m.b1[0].length : 0).fill(0));
  }
  if (kind === "parametric") {
    const grid = m.parameter.grid;
    $("thetaname").textContent = m.parameter.name || "θ";
    $("thetarange").textContent = `grid ${fmtNum(grid[0])} … ${fmtNum(grid[grid.length - 1])}`;
    $("theta").value = fmtNum(grid[Math.floor(grid.length / 2)]);
  }
  $("forgetting").value = m && m.forgetting !== undefined ? m.forgetting : DEFAULT_FORGETTING;
}

async function chooseModel() {
  const name = $("model").value;
  try {
    if (name && !examples.has(name)) examples.set(name, await api(`/v1/examples/${encodeURIComponent(name)}`));
    fitForm(chosenModel());
  } catch (e) { say(e.message); }
}

function numberList(field, text) {
  const v = text.split(/[\s,;]+/).filter((s) => s !== "").map(Number);
  if (v.some((x) => !Number.isFinite(x))) throw new Error(`${field}: give numbers separated by commas`);
  return v;
}

// The estimator's model: the chosen example, or for the built-in HTS the
// one the server builds for a simulation without a model (the paper's HTS
// whose identification expects the run's noise and disturbance).
function modelFor(identification, noise, disturbance) {
  const example = chosenModel();
  const m = example ? structuredClone(example) : { kind: "hts" };
  if (!example && identification) {
    const amp = disturbance ? disturbance.amplitude : 0;
    const v = [noise[0] ** 2 + 0.5 * amp * amp, noise[1] ** 2].map((x) => Math.max(x, MIN_VARIANCE));
    m.identification = { measurement_noise: [[v[0], 0], [0, v[1]]] };
  }
  if (!identification) delete m.identification;
  const f = $("forgetting").value.trim();
  if (f !== "") m.forgetting = Number(f);
  return m;
}

function simulationBody(identification, seed) {
  const kind = form.dataset.kind;
  const noise = numberList("noise", $("noise").value);
  const body = { duration: Number($("duration").value), speed: Number($("speed").value), seed, noise };
  if (kind === "hts") {
    body.mass = Number($("mass").value);
    const amp = Number($("damp").value) || 0;
    if (amp > 0) body.disturbance = { amplitude: amp, frequency: Number($("dfreq").value) || 1 };
  } else {
    body.process_noise = numberList("process noise", $("pnoise").value);
  }
  if (kind === "parametric") body.theta = Number($("theta").value);
  body.model = modelFor(identification, noise, body.disturbance);
  if ($("diag").checked) body.diagnostics = true;
  body.label = simulationLabel(body, identification);
  return body;
}

// A label for the session list: the model, the truth, identification off.
function simulationLabel(body, identification) {
  const m = chosenModel();
  const what = body.mass !== undefined ? `${m ? $("model").value : "HTS"}, ${body.mass} kg`
    : body.theta !== undefined ? `${$("model").value}, ${m.parameter.name || "θ"} = ${body.theta}` : $("model").value;
  return identification && form.dataset.ident === "yes" ? what : `${what}, no identification`;
}

async function startSimulation(identification, seed) {
  const body = simulationBody(identification, seed);
  const s = await api("/v1/simulations", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
  if (s && s.id && s.token) tokens.set(s.id, s.token);
  if (s && s.id && body.theta !== undefined) truths.set(s.id, body.theta);
  return s;
}

// ---------------------------------------------------------------- axes

function surface(canvas) {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(10, Math.round(r.width)), h = Math.max(10, Math.round(r.height));
  if (canvas.width !== w * dpr || canvas.height !== h * dpr) { canvas.width = w * dpr; canvas.height = h * dpr; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  ctx.font = FONT;
  return { ctx, w, h };
}

// The 1-2-5 steps for a span, finest first: from the first giving at most
// `most` ticks up to the last giving at least two (at most half the span).
function tickSteps(span, most) {
  const out = [];
  let prev = 0;
  for (let mag = Math.pow(10, Math.floor(Math.log10(span / most)) - 1); ; mag *= 10) {
    for (const m of [1, 2, 5]) {
      const step = m * mag;
      if (step > span / 2) return out.length ? out : [prev];
      if (span / step <= most) out.push(step);
      prev = step;
    }
  }
}

// The whole multiples of `step` in [lo, hi].
function multiples(lo, hi, step) {
  const values = [];
  for (let k = Math.ceil(lo / step - 1e-9); k * step <= hi + step * 1e-9; k++) values.push(k * step);
  return values;
}

// Labels for ticks `step` apart: as many decimals as the step needs (a
// narrow range far from 0 gets more), exponent form for very large or small
// numbers, and more digits until no two labels are the same.
function tickLabels(values, step) {
  const big = Math.max(...values.map(Math.abs));
  const exp = big >= 1e6 || (big > 0 && big < 1e-3);
  const start = exp ? Math.floor(Math.log10(big)) - Math.floor(Math.log10(step))
                    : -Math.floor(Math.log10(step) + 1e-9);
  for (let digits = Math.max(0, start); ; digits++) {
    const labels = values.map((v) => {
      const x = Math.abs(v) < step * 1e-6 ? 0 : v; // no "-0.00", no "0e+0"
      return exp ? (x === 0 ? "0" : x.toExponential(digits)) : x.toFixed(digits);
    });
    if (new Set(labels).size === labels.length || digits >= 15) return labels;
  }
}

// Ticks for an axis `pixels` long over range r: the finest step with at
// most one tick per `spacing` px whose labels (`sizeOf` px long along the
// axis) do not touch; always two ticks at least.
function axisTicks(r, pixels, spacing, sizeOf) {
  const span = r[1] - r[0];
  if (!(span > 0 && Number.isFinite(span))) return { values: [r[0]], labels: [fmtNum(r[0])] };
  let best = null;
  for (const step of tickSteps(span, Math.max(2, Math.floor(pixels / spacing)))) {
    const values = multiples(r[0], r[1], step);
    best = { values, labels: tickLabels(values, step) };
    if ((step / span) * pixels >= Math.max(...best.labels.map(sizeOf)) + 6) break;
  }
  return best;
}

function yAxisLabel(ctx, P, text) {
  ctx.save();
  ctx.fillStyle = "#333"; ctx.textAlign = "center"; ctx.textBaseline = "top";
  ctx.translate(2, (P.t + P.b) / 2); ctx.rotate(-Math.PI / 2);
  ctx.fillText(text, 0, 0);
  ctx.restore();
}

// The time (or other) axis at the bottom of the box: ticks, labels, axis name.
function xAxis(ctx, P, xr, name) {
  const X = (x) => P.l + ((x - xr[0]) / (xr[1] - xr[0])) * (P.r - P.l);
  const width = (l) => ctx.measureText(l).width;
  const { values, labels } = axisTicks(xr, P.r - P.l, 75, width);
  // A label that would stick out of the canvas is left out.
  const fits = labels.map((l, k) => X(values[k]) + width(l) / 2 <= ctx.canvas.clientWidth);
  const shown = labels.map((l, k) => ({ label: l, at: X(values[k]), size: width(l) })).filter((_, k) => fits[k]);
  ctx.fillStyle = "#666"; ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const t of shown) ctx.fillText(t.label, t.at, P.b + 4);
  ctx.fillStyle = "#333";
  ctx.fillText(name, (P.l + P.r) / 2, P.b + 18);
  return { X, ticks: { name, ticks: shown } };
}

// The plot box for ranges xr, yr with grid lines, tick labels and axis names.
// The ticks drawn are kept on the canvas (canvas.axes) for the browser test
// and for anyone inspecting the page.
function frame(canvas, ctx, w, h, xr, yr, names) {
  const top = 8, bottom = h - 34;
  const yt = axisTicks(yr, bottom - top, 40, () => FONT_PX);
  const yw = Math.max(...yt.labels.map((l) => ctx.measureText(l).width));
  const P = { l: 22 + yw, r: w - 18, t: top, b: bottom };
  const Y = (y) => P.b - ((y - yr[0]) / (yr[1] - yr[0])) * (P.b - P.t);
  ctx.strokeStyle = "#e3e3e3"; ctx.fillStyle = "#666"; ctx.lineWidth = 1;
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  yt.values.forEach((v, k) => {
    ctx.beginPath(); ctx.moveTo(P.l, Y(v)); ctx.lineTo(P.r, Y(v)); ctx.stroke();
    ctx.fillText(yt.labels[k], P.l - 4, Y(v));
  });
  const x = xAxis(ctx, P, xr, names.x);
  yAxisLabel(ctx, P, names.y);
  ctx.strokeStyle = "#999"; ctx.strokeRect(P.l, P.t, P.r - P.l, P.b - P.t);
  canvas.axes = {
    x: x.ticks,
    y: { name: names.y, ticks: yt.labels.map((l, k) => ({ label: l, at: Y(yt.values[k]), size: FONT_PX })) },
  };
  return { X: x.X, Y, P };
}

// A padded range of the finite values. A range narrower than 1e-5 of its
// magnitude is widened to that: finer wiggles are rounding, and their tick
// labels would need ten digits. All zero: [-1, 1].
function padRange(lo, hi) {
  const least = 1e-5 * Math.max(Math.abs(lo), Math.abs(hi));
  if (!Number.isFinite(lo) || !(least > 0)) return [-1, 1];
  if (hi - lo < least) {
    const mid = (lo + hi) / 2;
    return [mid - least / 2, mid + least / 2];
  }
  const m = (hi - lo) * 0.06;
  return [lo - m, hi + m];
}

// A time span as an axis range (estimates at a single time still get one).
const padTime = (t0, t1) => (t1 > t0 ? [t0, t1] : [t0 - 0.5, t0 + 0.5]);

function note(ctx, w, h, text) {
  ctx.fillStyle = "#888"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
  ctx.fillText(text, w / 2, h / 2);
}

function clip(ctx, P) { ctx.save(); ctx.beginPath(); ctx.rect(P.l, P.t, P.r - P.l, P.b - P.t); ctx.clip(); }

// ---------------------------------------------------------------- time plots

// A time plot of `lines` ({s: series, y: estimate -> number, color, width?,
// dash?} or a band {s, lo, hi, fill}) on axes named names.y against t;
// names.range(lines, from) may choose the value range, names.extra(ctx, X,
// Y) draw more in the box. The resets and model changes of the series drawn
// are vertical lines (kept on canvas.marks for the test and for inspection).
function lineChart(canvas, lines, names) {
  const { ctx, w, h } = surface(canvas);
  const drawn = lines.filter((l) => l.s && l.s.est.length >= 2);
  if (!drawn.length) { canvas.axes = null; canvas.marks = []; note(ctx, w, h, names.empty || "waiting for estimates"); return; }
  const t0 = Math.min(...drawn.map((l) => l.s.est[0].t));
  const t1 = Math.max(...drawn.map((l) => l.s.last.t));
  // Past two seconds, the value range skips the first one, and the second
  // after each reset: the transient (the prior's wide bounds) would flatten
  // the rest.
  const long = t1 - t0 > 2;
  const from = long ? t0 + 1 : t0;
  const settling = long ? resetsOf(drawn) : [];
  const yr = names.range ? names.range(drawn, from) : valueRange(drawn, from, settling);
  const { X, Y, P } = frame(canvas, ctx, w, h, padTime(t0, t1), yr, { x: "t (s)", y: names.y });
  clip(ctx, P);
  for (const l of drawn) (l.fill ? band : polyline)(ctx, l, X, Y, Math.max(1, Math.floor(l.s.est.length / (P.r - P.l))));
  if (names.extra) names.extra(ctx, X, Y);
  canvas.marks = drawMarks(ctx, P, X, drawn, t0, t1);
  ctx.restore();
  ctx.setLineDash([]);
}

// The resets (and model changes) of the series drawn, within [t0, t1]: a
// dashed vertical line each.
function drawMarks(ctx, P, X, drawn, t0, t1) {
  const ids = [...new Set(drawn.map((l) => l.s.id))];
  const shown = ids.flatMap((id) => marks.get(id) || []).filter((m) => m.t >= t0 && m.t <= t1);
  ctx.lineWidth = 1.5; ctx.setLineDash([4, 3]);
  for (const m of shown) {
    ctx.strokeStyle = m.kind === "model" ? COLORS.model : COLORS.reset;
    ctx.beginPath(); ctx.moveTo(X(m.t), P.t); ctx.lineTo(X(m.t), P.b); ctx.stroke();
  }
  ctx.setLineDash([]);
  return shown.map((m) => ({ t: m.t, kind: m.kind }));
}

// The times of the resets of the series drawn.
const resetsOf = (drawn) => [...new Set(drawn.map((l) => l.s.id))]
  .flatMap((id) => marks.get(id) || []).filter((m) => m.kind === "reset").map((m) => m.t);

// The padded range of the lines' values from `from` on, leaving out the
// second after each time of `settling` (unless nothing would be left).
function valueRange(lines, from, settling = []) {
  let lo = Infinity, hi = -Infinity;
  for (const l of lines) {
    for (const e of l.s.est) {
      if (e.t < from || settling.some((r) => e.t >= r && e.t < r + 1)) continue;
      for (const f of l.fill ? [l.lo, l.hi] : [l.y]) {
        const v = f(e);
        if (Number.isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
      }
    }
  }
  if (lo > hi && settling.length) return valueRange(lines, from);
  return padRange(lo, hi);
}

// Canvas coordinates stay within reach (a huge early bound would overflow the path).
const near = (y) => Math.max(-1e5, Math.min(1e5, y));

function polyline(ctx, l, X, Y, stride) {
  const est = l.s.est;
  ctx.strokeStyle = l.color; ctx.lineWidth = l.width || 1.3; ctx.setLineDash(l.dash || []);
  ctx.beginPath();
  let pen = false;
  for (let i = 0; i < est.length; i += stride) {
    const v = l.y(est[i]);
    if (!Number.isFinite(v)) { pen = false; continue; }
    const x = X(est[i].t), y = near(Y(v));
    if (pen) ctx.lineTo(x, y); else { ctx.moveTo(x, y); pen = true; }
  }
  ctx.stroke();
}

// A filled band between l.lo and l.hi, one polygon per stretch of finite values.
function band(ctx, l, X, Y, stride) {
  ctx.fillStyle = l.fill;
  let run = [];
  const flush = () => {
    if (run.length > 1) {
      ctx.beginPath();
      run.forEach(([x, lo], k) => (k ? ctx.lineTo(x, lo) : ctx.moveTo(x, lo)));
      for (let k = run.length - 1; k >= 0; k--) ctx.lineTo(run[k][0], run[k][2]);
      ctx.fill();
    }
    run = [];
  };
  for (let i = 0; i < l.s.est.length; i += stride) {
    const e = l.s.est[i], lo = l.lo(e), hi = l.hi(e);
    if (Number.isFinite(lo) && Number.isFinite(hi)) {
      run.push([X(e.t), near(Y(lo)), near(Y(hi))]);
    } else flush();
  }
  flush();
}

// State i: its set bounds, the truth, the SVE centre and the MMAE's mean (and
// in compare mode the bounds of the run without identification).
function drawState(canvas, i) {
  const m = state.main, c = state.compare;
  // An empty set (not realizable) has no bounds: its zero-width "bounds" are not drawn.
  const bound = (k) => (e) => (e.realizable && e.bounds ? e.bounds[i][k] : NaN);
  const lines = [
    { s: m, y: bound(0), color: COLORS.bound }, { s: m, y: bound(1), color: COLORS.bound },
    { s: m, y: (e) => e.ident && e.ident.mmae[i], color: COLORS.mmae },
    { s: m, y: (e) => e.truth && e.truth[i], color: COLORS.truth, width: 1.6 },
    { s: m, y: (e) => e.centre && e.centre[i], color: COLORS.centre, dash: [5, 3] },
  ];
  if (c) lines.unshift({ s: c, y: bound(0), color: COLORS.withoutId, dash: [2, 2] }, { s: c, y: bound(1), color: COLORS.withoutId, dash: [2, 2] });
  lineChart(canvas, lines, { y: axisName(state.view.states[i]) });
}

// The MMAE's estimate of the parameter: its identified interval (band), its
// mean, and the truth where known.
function drawParameter(canvas) {
  const { param, truth } = state.view, m = state.main;
  const lines = [
    { s: m, lo: (e) => e.ident && e.ident.interval[0], hi: (e) => e.ident && e.ident.interval[1], fill: COLORS.band },
    { s: m, y: (e) => e.ident && e.ident.mean, color: COLORS.param, width: 1.6 },
  ];
  if (Number.isFinite(truth)) lines.push({ s: m, y: () => truth, color: COLORS.truth, dash: [6, 3] });
  lineChart(canvas, lines, { y: axisName(param), empty: "waiting for identification" });
}

function drawTerm(canvas, k) {
  const term = state.view.terms[k];
  lineChart(canvas, [{ s: state.main, y: (e) => e.ident && e.ident.halfWidths[k], color: COLORS.term, width: 1.6 }],
            { y: axisName(term), empty: "waiting for identification" });
}

// The budget share of each measurement (diagnostics): the drop of ρ it
// causes alone over the budget left before it, d + ρ. Where the model has a
// gate, its threshold (dashed) and the measurements it refused (dots). The
// range is 0 to a little above the 98th percentile (and the threshold): an
// outlier's share can be thousands, and would flatten the rest; what is
// above is drawn at the top edge.
function drawBudget(canvas) {
  const gate = state.view.gate, m = state.main;
  const range = (drawn, from) => {
    const v = m.est.filter((e) => e.t >= from && Number.isFinite(e.share)).map((e) => e.share).sort((a, b) => a - b);
    let hi = v.length ? v[Math.min(v.length - 1, Math.floor(0.98 * v.length))] * 1.2 : 0;
    if (gate !== null) hi = Math.max(hi, gate * 1.25);
    return hi > 0 ? [0, hi] : [0, 1];
  };
  const extra = (ctx, X, Y) => {
    if (gate === null) return;
    ctx.fillStyle = COLORS.gated;
    for (const e of m.est) {
      if (e.gated) { ctx.beginPath(); ctx.arc(X(e.t), Math.max(Y(e.share ?? gate), 12), 3, 0, 7); ctx.fill(); }
    }
  };
  const lines = [{ s: m, y: (e) => e.share, color: COLORS.share, width: 1.8 }];
  if (gate !== null) lines.push({ s: m, y: () => gate, color: COLORS.gate, dash: [6, 3] });
  lineChart(canvas, lines, { y: "budget share", range, extra, empty: "waiting for estimates with diagnostics" });
}

// ---------------------------------------------------------------- the set

// The projection of {x: (x-c)' E^-1 (x-c) <= 1} on states (i, j): the
// ellipse of E's 2x2 block centred at (c_i, c_j), drawn via its Cholesky factor.
function projectedEllipse(c, E, i, j) {
  const l11 = Math.sqrt(Math.max(E[i][i], 0));
  const l21 = l11 > 0 ? E[j][i] / l11 : 0;
  const l22 = Math.sqrt(Math.max(E[j][j] - l21 * l21, 0));
  const pts = [];
  for (let k = 0; k <= 96; k++) {
    const s = (2 * Math.PI * k) / 96, a = Math.cos(s), b = Math.sin(s);
    pts.push([c[i] + l11 * a, c[j] + l21 * a + l22 * b]);
  }
  return pts;
}

// The sets to draw, each with its colour: the open run's, and in compare
// mode the run without identification.
function setsShown() {
  const sets = [{ s: state.main, color: COLORS.withId }];
  if (state.compare) sets.push({ s: state.compare, color: COLORS.withoutId });
  return sets.filter(({ s }) => s && s.last && s.last.shape && s.last.realizable);
}

function drawSet(canvas) {
  const { ctx, w, h } = surface(canvas);
  const [i, j] = state.pair;
  const last = state.main && state.main.last;
  if (!last) { canvas.axes = null; note(ctx, w, h, "waiting for estimates"); return; }
  const sets = setsShown();
  if (!sets.length) {
    canvas.axes = null;
    note(ctx, w, h, last.realizable ? "the set is unbounded (not verifiable)" : "the set is empty: the data contradict the model (not realizable)");
    return;
  }
  const curves = [];
  for (const { s, color } of sets) {
    s.trail.forEach((tr, k) => curves.push({ pts: projectedEllipse(tr.c, tr.shape, i, j), color, alpha: 0.12 + 0.4 * (k / TRAIL_LEN), width: 1 }));
    curves.push({ pts: projectedEllipse(s.last.centre, s.last.shape, i, j), color, alpha: 1, width: 2 });
  }
  const truth = last.truth;
  const now = curves.filter((cv) => cv.alpha === 1).flatMap((cv) => cv.pts);
  if (truth) now.push([truth[i], truth[j]]);
  const xr = padRange(Math.min(...now.map((p) => p[0])), Math.max(...now.map((p) => p[0])));
  const yr = padRange(Math.min(...now.map((p) => p[1])), Math.max(...now.map((p) => p[1])));
  const states = state.view.states;
  const { X, Y, P } = frame(canvas, ctx, w, h, xr, yr, { x: axisName(states[i]), y: axisName(states[j]) });
  clip(ctx, P);
  for (const cv of curves) {
    ctx.globalAlpha = cv.alpha; ctx.strokeStyle = cv.color; ctx.lineWidth = cv.width;
    ctx.beginPath();
    cv.pts.forEach((p, k) => (k ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    ctx.stroke();
  }
  ctx.globalAlpha = 1;
  for (const { s, color } of sets) {
    ctx.fillStyle = color; ctx.beginPath(); ctx.arc(X(s.last.centre[i]), Y(s.last.centre[j]), 3, 0, 7); ctx.fill();
  }
  if (truth) { ctx.fillStyle = COLORS.truth; ctx.fillRect(X(truth[i]) - 3, Y(truth[j]) - 3, 6, 6); }
  ctx.restore();
  compareText(sets);
}

// Compare mode: the two sets' sizes and their ratio, in the set's caption.
function compareText(sets) {
  const el = $("cmp");
  if (!el) return;
  if (!state.compare || sets.length !== 2) { el.textContent = ""; return; }
  const withId = sets[0].s.last.volume, without = sets[1].s.last.volume;
  el.textContent = ` · ${volumeName()} with ${fmtNum(withId)}, without ${fmtNum(without)}, ratio ${fmtNum(withId / without, 3)}`;
}

const volumeName = () => ({ 1: "length", 2: "area" }[state.view.n] || "volume");

// ---------------------------------------------------------------- the posterior

// The MMAE's posterior over time: one row per grid value (labelled with
// it), brightness the square root of the probability; the truth marked on
// the right where known.
function drawPosterior(canvas) {
  const { ctx, w, h } = surface(canvas);
  const est = state.main.est.filter((e) => e.ident);
  if (!est.length) { canvas.axes = null; note(ctx, w, h, "waiting for identification"); return; }
  const { param, truth } = state.view;
  const labels = gridLabels(param.grid);
  const k = param.grid.length;
  const lw = Math.max(...labels.map((l) => ctx.measureText(l).width));
  const P = { l: 22 + lw, r: w - 16, t: 8, b: h - 34 };
  const ch = (P.b - P.t) / k;
  posteriorPixels(ctx, P, est, k);
  // Row labels: all of them when they fit, else every other (or fewer).
  const every = Math.max(1, Math.ceil(FONT_PX / ch));
  const rows = [];
  ctx.fillStyle = "#666"; ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (let r = 0; r < k; r += every) {
    const at = P.b - (r + 0.5) * ch;
    ctx.fillText(labels[r], P.l - 4, at);
    rows.push({ label: labels[r], at, size: FONT_PX });
  }
  if (Number.isFinite(truth)) markTruth(ctx, P, param.grid, truth, ch);
  const x = xAxis(ctx, P, padTime(est[0].t, est[est.length - 1].t), "t (s)");
  yAxisLabel(ctx, P, axisName(param));
  canvas.axes = { x: x.ticks, y: { name: axisName(param), ticks: rows } };
}


function posteriorPixels(ctx, P, est, k) {
  const cols = Math.max(1, Math.min(est.length, Math.floor(P.r - P.l)));
  const cw = (P.r - P.l) / cols, ch = (P.b - P.t) / k;
  for (let j = 0; j < cols; j++) {
    const p = est[Math.floor((j * est.length) / cols)].ident.probabilities;
    for (let i = 0; i < k; i++) {
      const v = p[i];
      if (Number.isFinite(v)) {
        const g = Math.round(255 * Math.sqrt(Math.min(1, Math.max(0, v))));
        ctx.fillStyle = `rgb(${g},${g},${g})`;
      } else ctx.fillStyle = COLORS.missing;
      ctx.fillRect(P.l + j * cw, P.b - (i + 1) * ch, cw + 0.6, ch + 0.6);
    }
  }
}

// A triangle right of the image at the true parameter (between rows when
// the truth lies between grid values).
function markTruth(ctx, P, grid, truth, ch) {
  let r = 0;
  while (r < grid.length - 2 && truth > grid[r + 1]) r++;
  const f = grid.length > 1 ? Math.max(0, Math.min(1, (truth - grid[r]) / (grid[r + 1] - grid[r]))) : 0;
  const y = P.b - (r + f + 0.5) * ch;
  ctx.fillStyle = COLORS.truth;
  ctx.beginPath(); ctx.moveTo(P.r + 2, y); ctx.lineTo(P.r + 10, y - 5); ctx.lineTo(P.r + 10, y + 5); ctx.fill();
}

// ---------------------------------------------------------------- panels

function key(color, text, shape = "line") {
  const el = document.createElement("span");
  el.className = "key";
  el.innerHTML = `<i class="${shape}" style="--c:${color}"></i>`;
  el.append(text);
  return el;
}

// Legend keys grouped for a caption.
function keys(...items) {
  const el = document.createElement("span");
  el.className = "keys";
  el.append(...items);
  return el;
}

function addPanel(id, caption, draw, extra) {
  const fig = document.createElement("figure");
  const cap = document.createElement("figcaption");
  cap.append(caption);
  if (extra) cap.append(...extra);
  const canvas = document.createElement("canvas");
  canvas.id = id;
  canvas.dataset.testid = `plot-${id}`;
  canvas.setAttribute("role", "img");
  canvas.setAttribute("aria-label", caption);
  fig.append(cap, canvas);
  $("plots").append(fig);
  state.panels.push({ fig, canvas, draw: () => draw(canvas) });
  return fig;
}

// The two selects that choose the states the set is projected on; choosing
// the state the other shows swaps them.
function pairControls(states) {
  const wrap = document.createElement("span");
  wrap.className = "pair";
  const selects = [0, 1].map((axis) => {
    const sel = document.createElement("select");
    sel.id = axis ? "pair-y" : "pair-x";
    sel.title = axis ? "state on the vertical axis" : "state on the horizontal axis";
    states.forEach((st, k) => sel.add(new Option(st.name, String(k))));
    sel.value = String(state.pair[axis]);
    return sel;
  });
  selects.forEach((sel, axis) => sel.addEventListener("change", () => {
    const k = Number(sel.value), other = 1 - axis;
    if (k === state.pair[other]) { state.pair[other] = state.pair[axis]; selects[other].value = String(state.pair[other]); }
    state.pair[axis] = k;
    state.dirty = true;
  }));
  wrap.append(" on ", selects[0], " × ", selects[1]);
  return wrap;
}

function setLegend() {
  const el = state.compare
    ? keys(key(COLORS.withId, "with identification"), key(COLORS.withoutId, "without identification"))
    : keys(key(COLORS.withId, "set now"), key(COLORS.withId, "earlier sets", "faint"));
  el.id = "setlegend";
  el.append(key(COLORS.truth, "truth", "square"));
  return el;
}

// The keys of the time plots, shown above them.
function buildLegend(view) {
  const el = $("legend");
  el.innerHTML = "";
  el.append(key(COLORS.truth, "truth"), key(COLORS.centre, "SVE centre", "dash"), key(COLORS.bound, "set bounds"));
  if (view.param) el.append(key(COLORS.mmae, "MMAE mean"));
  if (state.compare) el.append(key(COLORS.withoutId, "set bounds without identification", "dot"));
  if (view.param) el.append(key(COLORS.param, `${view.param.name}: MMAE mean`), key(COLORS.band, "identified interval", "block"));
  const reset = key(COLORS.reset, "reset", "dash");
  reset.id = "resetkey";
  const model = key(COLORS.model, "model changed", "dash");
  model.id = "modelkey";
  el.append(reset, model);
  showMarkKeys();
}

// The legend's keys of the marks, shown once the open session has some.
function showMarkKeys() {
  const kinds = new Set((marks.get(state.current) || []).map((m) => m.kind));
  if ($("resetkey")) $("resetkey").hidden = !kinds.has("reset");
  if ($("modelkey")) $("modelkey").hidden = !kinds.has("model");
}

// The states' panels beyond MAX_STATE_PANELS states: checkboxes choose which show.
function stateChooser(view, figs) {
  const box = $("statechecks");
  box.innerHTML = "";
  $("statechooser").hidden = view.n <= MAX_STATE_PANELS;
  figs.forEach((fig, i) => {
    fig.hidden = i >= MAX_STATE_PANELS;
    const label = document.createElement("label");
    const cb = document.createElement("input");
    cb.type = "checkbox"; cb.checked = !fig.hidden; cb.dataset.state = String(i);
    cb.addEventListener("change", () => { fig.hidden = !cb.checked; state.dirty = true; });
    label.append(cb, view.states[i].name);
    box.append(label);
  });
}

function buildPanels(view) {
  $("plots").innerHTML = "";
  state.panels = [];
  state.pair = [0, Math.min(1, view.n - 1)];
  const figs = view.states.map((st, i) =>
    addPanel(`state-${i}`, `${axisName(st)}: truth, SVE centre and set bounds${view.param ? ", MMAE" : ""}`, (c) => drawState(c, i)));
  stateChooser(view, figs);
  if (view.n >= 2) {
    const cmp = document.createElement("span");
    cmp.id = "cmp";
    addPanel("ellipse", "The set projected", drawSet, [pairControls(view.states), ": now and a trail", cmp, setLegend()]);
  }
  if (view.param) {
    const mark = Number.isFinite(view.truth) ? [keys(key(COLORS.truth, "truth", "tri"))] : [];
    addPanel("probs", `MMAE posterior over ${view.param.name} (row = grid value; black 0, white 1, square-root scale)`, drawPosterior, mark);
    addPanel("param", `${axisName(view.param)}: MMAE mean and identified interval${Number.isFinite(view.truth) ? ", truth" : ""}`, drawParameter);
    view.terms.forEach((term, k) => addPanel(`term-${k}`, `${axisName(term)}: ${term.what}, over time`, (c) => drawTerm(c, k)));
  }
  if (view.diagnostics) {
    const gateKeys = view.gate !== null
      ? [key(COLORS.gate, `gate at ${fmtNum(view.gate)}`, "dash"), key(COLORS.gated, "refused by the gate", "square")] : [];
    addPanel("budget", "Budget share of each measurement: the drop of ρ it causes, over d + ρ before it",
             drawBudget, [keys(key(COLORS.share, "budget share"), ...gateKeys)]);
  }
  buildLegend(view);
  $("volumename").textContent = volumeName();
  $("paramname").textContent = view.param ? view.param.name : "identification";
}

// ---------------------------------------------------------------- status

const NOT_REALIZABLE = "Not realizable: the data contradict the model (d + ρ < 0). No state is consistent with " +
  "the model, its noise budget and the measurements, so the set is empty; its centre, bounds and size mean " +
  "nothing from here on. Causes: noise or disturbances larger than the model allows, a wrong model, or a long " +
  "run without forgetting (λ = 0), which spends the budget d for good; forgetting (λ > 0) lets it recover.";
const NOT_VERIFIABLE = "Not verifiable: P is no longer finite and positive definite, so the set is unbounded " +
  "and its bounds are not guarantees.";

function badge(id, ok) {
  const el = $(id);
  el.className = "badge " + (ok ? "ok" : "bad");
  el.textContent = (ok ? "" : "not ") + id;
}

function notice(e) {
  const text = [e.realizable ? "" : NOT_REALIZABLE, e.verifiable ? "" : NOT_VERIFIABLE].filter(Boolean).join(" ");
  $("notice").hidden = !text;
  $("notice").textContent = text;
}

function parameterText(e, param) {
  if (!param) return "off";
  if (!e.ident) return "–";
  const unit = param.unit ? ` ${param.unit}` : "";
  const [lo, hi] = e.ident.interval;
  return `${fmtNum(e.ident.mean)} ± ${fmtNum(e.ident.std, 2)}${unit} [${fmtNum(lo)}, ${fmtNum(hi)}]`;
}

function status() {
  const info = state.info;
  $("count").textContent = info ? String(info.samples) : "–";
  $("runstatus").textContent = info ? info.status : "–";
  $("runstatus").className = "badge " + (info && info.status === "running" ? "ok" : "");
  const e = state.main && state.main.last;
  if (!e) return;
  badge("realizable", e.realizable);
  badge("verifiable", e.verifiable);
  notice(e);
  $("t").textContent = fmtTime(e.t);
  $("centre").textContent = centreText(e);
  $("rho").textContent = e.rho == null ? "–" : e.rho.toFixed(4);
  $("area").textContent = !e.realizable ? "– (empty set)" : e.volume == null ? "–" : e.volume.toPrecision(4);
  $("paramest").textContent = parameterText(e, state.view.param);
  showMarkKeys();
}

function draw() {
  if (state.dirty && state.main) {
    state.dirty = false;
    for (const p of state.panels) if (!p.fig.hidden) p.draw();
    status();
  }
  requestAnimationFrame(draw);
}

// ---------------------------------------------------------------- reset

const centreText = (e) => (e.centre ? `(${e.centre.map((v) => v.toFixed(4)).join(", ")})` : "unbounded");

// Resets the open session's estimator to its model's initial set (POST
// .../reset, an empty body). The token is the one this page got when it
// started the session, else the token field's (not kept anywhere else).
async function resetSession() {
  const id = state.current;
  if (!id) return;
  const token = tokens.get(id) || $("token").value.trim();
  if (!token) {
    $("token").hidden = false;
    $("token").focus();
    say("Reset needs the session's token (this page did not start the session): paste it in the token field");
    return;
  }
  say("");
  try {
    const e = await api(`/v1/sessions/${encodeURIComponent(id)}/reset`, {
      method: "POST",
      headers: { Authorization: `Bearer ${token}`, "Content-Type": "application/json" },
      body: "{}",
    });
    if (id === state.current) say(`reset: the estimator restarted at t = ${fmtTime(e.t)} s, centre ${centreText(e)}`);
  } catch (err) { say(`reset: ${err.message}`); }
}

// ---------------------------------------------------------------- wiring

$("session").addEventListener("change", (ev) => open(ev.target.value));
$("refresh").addEventListener("click", () => loadSessions().catch((e) => say(e.message)));
$("resetform").addEventListener("submit", (ev) => { ev.preventDefault(); resetSession(); });
$("model").addEventListener("change", chooseModel);
form.addEventListener("submit", async (ev) => {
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
// For tests and for anyone checking the page: drops the open session's
// subscriber sockets as a failing network would; the page reopens them.
window.dashboard = {
  dropStreams: () => [state.main, state.compare].forEach((s) => s && s.ws && s.ws.close(4000, "dropped")),
};
setInterval(poll, POLL_MS);

fitForm(null);
loadExamples().catch((e) => say(`examples: ${e.message}`));
loadSessions().catch((e) => say(e.message));
requestAnimationFrame(draw);
