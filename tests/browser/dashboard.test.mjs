// The dashboard in a real browser: Debian's Chromium driven by playwright-core,
// against a running server (SVED_URL). Starts simulations from the page (the
// HTS live, a parametric model, compare mode) and through the API (a long HTS
// run, a five-state model), and checks what a user sees: every plot draws
// and updates, the numbers shown are the API's, a panel per state, the set
// projected on a chosen pair of states with named axes, the posterior's rows
// labelled with the grid, tick labels that differ and do not overlap, the
// legend above the plots, and a plain explanation when the set is empty.
// Saves screenshots (SCREENSHOT, default dashboard.png; SCREENSHOT_PARAMETRIC,
// default dashboard_parametric.png).
//
// The machine may be slow and loaded: every wait is for a condition, with
// generous timeouts, never a fixed sleep.
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { chromium } from "playwright-core";

const URL = process.env.SVED_URL || "http://127.0.0.1:8080";
const SHOT = process.env.SCREENSHOT || "dashboard.png";
const SHOT_PARAMETRIC = process.env.SCREENSHOT_PARAMETRIC || "dashboard_parametric.png";
const WAIT = { timeout: 60000 };

let browser;

before(async () => {
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
});
after(async () => { await browser?.close(); });

async function api(path, opts) {
  const r = await fetch(URL + path, opts);
  const body = r.status === 204 ? null : await r.json();
  assert.ok(r.ok, `${path}: HTTP ${r.status} ${JSON.stringify(body)}`);
  return body;
}

const post = (path, body) =>
  api(path, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });

/// A session's view once its simulation has run to the end.
async function finished(id) {
  const deadline = Date.now() + WAIT.timeout;
  for (;;) {
    const s = await api(`/v1/sessions/${id}`);
    if (s.status !== "running") return s;
    assert.ok(Date.now() < deadline, `simulation ${id} still running`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

/// A page on the dashboard (path: e.g. "/?session=ID"), collecting its errors.
async function openPage(path = "/") {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
  page.errors = [];
  page.on("pageerror", (e) => page.errors.push(String(e)));
  await page.goto(URL + path);
  await page.waitForFunction(() => document.querySelectorAll("#model option").length > 1, null, WAIT);
  return page;
}

/// A cheap fingerprint of a canvas: its pixels as a data URL.
const pixels = (page, id) => page.$eval(`#${id}`, (c) => c.toDataURL());

/// Pixels of a canvas within a few levels of the colour "#rrggbb".
const colourCount = (page, id, colour) => page.$eval(`#${id}`, (c, hex) => {
  const want = [1, 3, 5].map((k) => parseInt(hex.slice(k, k + 2), 16));
  const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] > 200 && want.every((v, k) => Math.abs(d[i + k] - v) < 12)) n++;
  }
  return n;
}, colour);

/// The visible plots' ids (the canvases in figures that are not hidden).
const visiblePlots = (page) =>
  page.$$eval("#plots figure:not([hidden]) canvas", (cs) => cs.map((c) => c.id));

/// Every visible plot has two axes with names and at least two tick labels
/// each, all different, short, and not overlapping along their axis.
async function assertReadableAxes(page) {
  const axes = await page.$$eval("#plots figure:not([hidden]) canvas",
    (cs) => cs.map((c) => ({ id: c.id, axes: c.axes })));
  for (const { id, axes: a } of axes) {
    assert.ok(a, `plot ${id} has axes`);
    for (const dir of ["x", "y"]) {
      const { name, ticks } = a[dir];
      const labels = ticks.map((t) => t.label);
      const where = `plot ${id}, ${dir} axis (${labels.join(" ")})`;
      assert.ok(name && name.length > 0, `${where}: has a name`);
      assert.ok(ticks.length >= 2, `${where}: at least two ticks`);
      assert.equal(new Set(labels).size, labels.length, `${where}: labels all differ`);
      for (const l of labels) assert.ok(l.length <= 10, `${where}: label ${l} is short`);
      const sorted = [...ticks].sort((p, q) => p.at - q.at);
      for (let k = 1; k < sorted.length; k++) {
        const gap = sorted[k].at - sorted[k - 1].at;
        assert.ok(gap >= (sorted[k].size + sorted[k - 1].size) / 2, `${where}: ${sorted[k - 1].label} and ${sorted[k].label} overlap`);
      }
    }
  }
}

const text = (page, id) => page.$eval(`#${id}`, (e) => e.textContent);

/// Clicks a button that starts a simulation; the id of the session the page
/// then shows (one that did not exist before).
async function startFromPage(page, button) {
  const before = (await api("/v1/sessions")).map((s) => s.id);
  await page.click(button);
  const handle = await page.waitForFunction((old) => {
    const id = document.getElementById("session").value;
    return id && !old.includes(id) && id;
  }, before, WAIT);
  return handle.jsonValue();
}

/// The page shows the session's own sample count once the run ended.
async function waitFinished(page, id) {
  const s = await finished(id);
  await page.waitForFunction((n) => document.getElementById("runstatus").textContent !== "running" &&
    document.getElementById("count").textContent === String(n), s.samples, WAIT);
  return s;
}

test("a live HTS simulation started from the page: plots draw and update, numbers are the API's", async () => {
  const page = await openPage();
  try {
    await page.fill("#mass", "65");
    await page.fill("#speed", "1");
    await page.check("#ident");
    const id = await startFromPage(page, "#start");
    // The counter is the session's own count of samples (polled), not what the page received.
    await page.waitForFunction(() => Number(document.getElementById("count").textContent) > 50, null, WAIT);

    // Every plot draws, and keeps changing as estimates arrive.
    const plots = await visiblePlots(page);
    assert.deepEqual(plots, ["state-0", "state-1", "ellipse", "probs", "param", "term-0", "term-1"]);
    const first = {};
    for (const p of plots) first[p] = await pixels(page, p);
    for (const p of plots) {
      await page.waitForFunction(([p, old]) => document.getElementById(p).toDataURL() !== old, [p, first[p]], WAIT);
    }

    // The numbers shown are the API's: read them at once, find that estimate in the history.
    const shown = await page.evaluate(() => Object.fromEntries(["t", "centre", "realizable", "verifiable", "count"]
      .map((k) => [k, document.getElementById(k).textContent])));
    const list = await api(`/v1/sessions/${id}/estimates?limit=1000`);
    const match = list.find((e) => e.t.toFixed(2) === shown.t);
    assert.ok(match, `t = ${shown.t} shown on the page is in the session's history`);
    assert.equal(shown.centre, `(${match.centre[0].toFixed(4)}, ${match.centre[1].toFixed(4)})`);
    assert.equal(shown.realizable, match.realizable ? "realizable" : "not realizable");
    assert.equal(shown.verifiable, match.verifiable ? "verifiable" : "not verifiable");
    const samples = (await api(`/v1/sessions/${id}`)).samples;
    assert.ok(Number(shown.count) <= samples && Number(shown.count) > samples - 500,
      `samples shown (${shown.count}) are the session's (${samples})`);

    // The set plot's axes are the HTS's states; the posterior's rows are the masses, in kg.
    const set = await page.$eval("#ellipse", (c) => c.axes);
    assert.equal(set.x.name, "θ (rad)");
    assert.equal(set.y.name, "θ̇ (rad/s)");
    const probs = await page.$eval("#probs", (c) => c.axes.y);
    assert.equal(probs.name, "rider mass (kg)");
    assert.deepEqual(probs.ticks.map((t) => t.label), ["50", "55", "60", "65", "70", "75", "80", "85", "90", "95", "100"]);
    await assertReadableAxes(page);

    // The legend sits above the plots, and stays in view when the page scrolls.
    const [legend, plotsTop] = await page.evaluate(() => [document.getElementById("legend").getBoundingClientRect().toJSON(),
      document.getElementById("plots").getBoundingClientRect().top]);
    assert.ok(legend.bottom <= plotsTop, "the legend is above the plots");
    assert.match(await text(page, "legend"), /truth.*SVE centre.*set bounds.*MMAE/);
    await page.evaluate(() => window.scrollTo(0, document.body.scrollHeight));
    const scrolled = await page.$eval("#legend", (e) => e.getBoundingClientRect().toJSON());
    assert.ok(scrolled.top >= 0 && scrolled.bottom <= 1100, "the legend stays in view");
    await page.evaluate(() => window.scrollTo(0, 0));

    await page.screenshot({ path: SHOT, fullPage: true });
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("a parametric simulation started from the page: a panel per state, the projected set, the labelled posterior", async () => {
  const page = await openPage();
  try {
    const examples = await api("/v1/examples");
    assert.ok(examples.some((e) => e.name === "mass_spring_damper"), "the examples are listed");
    const model = await api("/v1/examples/mass_spring_damper");
    await page.selectOption("#model", "mass_spring_damper");
    await page.waitForFunction(() => document.getElementById("simform").dataset.kind === "parametric", null, WAIT);
    assert.ok(await page.isVisible("#theta"), "a true-parameter field for a parametric model");
    assert.ok(!(await page.isVisible("#mass")), "no rider mass for it");
    assert.equal(await page.inputValue("#forgetting"), String(model.forgetting), "the model's own forgetting");
    // Fast (a minute in about three seconds), yet slow enough for the page
    // to follow the run live rather than read only the history's tail.
    await page.fill("#theta", "0.83");
    await page.fill("#speed", "20");
    await page.fill("#duration", "60");
    const id = await startFromPage(page, "#start");
    const session = await waitFinished(page, id);
    assert.equal(session.model.kind, "parametric");
    assert.equal(session.samples, 6000);
    await page.waitForFunction(() => document.getElementById("t").textContent === "60.00", null, WAIT);

    // One panel per state (n = 2), then the set, the posterior, the parameter and one per term.
    const plots = await visiblePlots(page);
    assert.deepEqual(plots, ["state-0", "state-1", "ellipse", "probs", "param", "term-0", "term-1", "term-2"]);
    assert.equal(await page.isVisible("#statechooser"), false, "no state chooser for two states");

    // The set projected on (x1, x2), drawn in its colour, axes named after the states.
    const set = await page.$eval("#ellipse", (c) => c.axes);
    assert.deepEqual([set.x.name, set.y.name], ["x1", "x2"]);
    assert.ok(await colourCount(page, "ellipse", "#d62728") > 100, "the set is drawn");

    // The posterior's rows: the grid's values, the axis the parameter's name.
    const rows = await page.$eval("#probs", (c) => c.axes.y);
    assert.equal(rows.name, "mass");
    assert.deepEqual(rows.ticks.map((t) => Number(t.label)), model.parameter.grid);
    assert.match(await text(page, "paramname"), /mass/);
    const latest = session.latest;
    assert.equal(await text(page, "centre"), `(${latest.centre.map((v) => v.toFixed(4)).join(", ")})`);
    await assertReadableAxes(page);

    await page.screenshot({ path: SHOT_PARAMETRIC, fullPage: true });
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("the demo's set-up after a long run: realizable, and every axis readable", async () => {
  // The demo: the HTS at 75 kg with identification and the default forgetting, here 300 s as fast as possible.
  const sim = await post("/v1/simulations", { mass: 75, identification: true, duration: 300, speed: 0, label: "long run" });
  assert.equal(sim.model.forgetting, 0.1, "a simulation gets forgetting 0.1 by default");
  const session = await finished(sim.id);
  assert.equal(session.samples, 30000);
  const page = await openPage(`/?session=${sim.id}`);
  try {
    await page.waitForFunction(() => document.getElementById("t").textContent === "300.00", null, WAIT);
    await waitFinished(page, sim.id);
    assert.equal(await text(page, "realizable"), "realizable");
    assert.equal(await page.isVisible("#notice"), false, "no warning");
    assert.ok(Number(await text(page, "area")) > 0, "the set has an area");
    // The posterior is not a black image: the 75 kg row is bright.
    assert.ok(await colourCount(page, "probs", "#ffffff") > 100, "the posterior shows its probable mass");
    await assertReadableAxes(page);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("compare mode: each set in its own colour, named in the set's legend", async () => {
  const page = await openPage();
  try {
    await page.fill("#speed", "0");
    await page.fill("#duration", "20");
    await startFromPage(page, "#compare");
    await page.waitForFunction(() => /ratio/.test(document.getElementById("cmp")?.textContent || ""), null, WAIT);
    const keys = await page.$$eval("#setlegend .key", (ks) => ks.map((k) =>
      [k.textContent, k.querySelector("i").style.getPropertyValue("--c").trim()]));
    const colour = Object.fromEntries(keys);
    assert.ok(colour["with identification"] && colour["without identification"] && colour.truth, JSON.stringify(keys));
    assert.equal(new Set(Object.values(colour)).size, 3, "three colours: with, without, truth");
    assert.ok(await colourCount(page, "ellipse", colour["with identification"]) > 50, "the set with identification is drawn");
    assert.ok(await colourCount(page, "ellipse", colour["without identification"]) > 50, "the set without identification is drawn");
    assert.match(await text(page, "legend"), /set bounds without identification/);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("five states: a chooser of the states shown; an empty set explained", async () => {
  const eye = (n) => Array.from({ length: n }, (_, i) => Array.from({ length: n }, (_, j) => (i === j ? 1 : 0)));
  const chain = eye(5).map((row, i) => row.map((v, j) => (i === j ? -1 : j === i + 1 ? 1 : 0)));
  // Measurement noise far above what r allows (sd 0.1 against r = 100 per
  // output): the data soon contradict the model, on purpose.
  const sim = await post("/v1/simulations", {
    model: { kind: "linear", a: chain, b1: [[0], [0], [0], [0], [1]], b2: [[0], [0], [0], [0], [1]],
             c: [[1, 0, 0, 0, 0], [0, 0, 1, 0, 0]], q: [[10]], r: [[100, 0], [0, 100]], p0: eye(5), x0: [0, 0, 0, 0, 0], d: 1 },
    noise: [0.1, 0.1], duration: 30, speed: 0, label: "chain of five",
  });
  await finished(sim.id);
  const page = await openPage(`/?session=${sim.id}`);
  try {
    await page.waitForFunction(() => document.querySelectorAll("#statechecks input").length === 5, null, WAIT);
    assert.deepEqual((await visiblePlots(page)).filter((p) => p.startsWith("state-")), ["state-0", "state-1", "state-2", "state-3"]);
    await page.check("#statechecks input[data-state='4']");
    await page.uncheck("#statechecks input[data-state='0']");
    assert.deepEqual((await visiblePlots(page)).filter((p) => p.startsWith("state-")), ["state-1", "state-2", "state-3", "state-4"]);

    // Not realizable: said in plain words, and the set plot says the set is empty.
    await page.waitForFunction(() => document.getElementById("realizable").textContent === "not realizable", null, WAIT);
    assert.ok(await page.isVisible("#notice"));
    assert.match(await text(page, "notice"), /data contradict the model.*the set is empty/);
    assert.match(await text(page, "area"), /empty/);
    assert.match(await text(page, "volumename"), /volume/);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("the set is projected on any chosen pair of states", async () => {
  // The DC motor (three states, two outputs), with less noise than its
  // identification expects: at that noise the run is soon not realizable.
  const model = await api("/v1/examples/dc_motor");
  const sim = await post("/v1/simulations", { model, theta: 0.012, noise: [0.0003, 0.003], duration: 10, speed: 0 });
  await finished(sim.id);
  const page = await openPage(`/?session=${sim.id}`);
  try {
    await page.waitForFunction(() => document.getElementById("ellipse")?.axes, null, WAIT);
    assert.deepEqual((await visiblePlots(page)).filter((p) => p.startsWith("state-")), ["state-0", "state-1", "state-2"]);
    await page.selectOption("#pair-x", "2");
    await page.waitForFunction(() => document.getElementById("ellipse").axes?.x.name === "x3", null, WAIT);
    // Choosing for one axis the state of the other swaps them.
    await page.selectOption("#pair-y", "2");
    await page.waitForFunction(() => {
      const a = document.getElementById("ellipse").axes;
      return a && a.x.name === "x2" && a.y.name === "x3";
    }, null, WAIT);
    assert.equal(await page.inputValue("#pair-x"), "1");
    const rows = await page.$eval("#probs", (c) => c.axes.y);
    assert.equal(rows.name, "inertia");
    assert.deepEqual(rows.ticks.map((t) => Number(t.label)), model.parameter.grid);
    await assertReadableAxes(page);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

/// Samples of x'' = u - 2 x - 0.4 x' from x = (0.5, -0.25), u = 1 after
/// 1 s, position measured (Euler at 1 ms), one far outlier at index `outlier`.
function oscillatorSamples(n, outlier) {
  let x = 0.5, v = -0.25;
  const out = [];
  for (let k = 1; k <= n; k++) {
    const u = k > 100 ? 1 : 0;
    for (let j = 0; j < 10; j++) { const a = u - 2 * x - 0.4 * v; x += 0.001 * v; v += 0.001 * a; }
    out.push({ t: k / 100, y: [k === outlier ? x + 50 : x + 0.001 * Math.sin(7 * k)], u: [u] });
  }
  return out;
}

test("a session with diagnostics and a gate: the budget share drawn; Reset with the token field", async () => {
  const model = { kind: "linear", a: [[0, 1], [-2, -0.4]], b1: [[0], [1]], b2: [[0], [1]], c: [[1, 0]],
                  q: [[100]], r: [[10]], p0: [[0.25, 0], [0, 0.25]], x0: [0.5, -0.25], d: 1, gate: { budget_share: 0.3 } };
  const s = await post("/v1/sessions", { model, diagnostics: true, label: "diagnostics and a gate" });
  const auth = { "Content-Type": "application/json", Authorization: `Bearer ${s.token}` };
  const samples = oscillatorSamples(300, 150);
  const out = await api(`/v1/sessions/${s.id}/samples`, { method: "POST", headers: auth, body: JSON.stringify(samples) });
  assert.equal(out[149].gated, true, "the outlier is gated");
  assert.ok(out.every((e) => e.diagnostics && (e.diagnostics.budget_share ?? 0) >= 0));
  const page = await openPage(`/?session=${s.id}`);
  try {
    await page.waitForFunction(() => document.getElementById("t").textContent === "3.00", null, WAIT);
    assert.deepEqual(await visiblePlots(page), ["state-0", "state-1", "ellipse", "budget"]);
    await page.waitForFunction(() => document.getElementById("budget").axes, null, WAIT);
    assert.equal(await page.$eval("#budget", (c) => c.axes.y.name), "budget share");
    assert.ok(await colourCount(page, "budget", "#00838f") > 100, "the budget share is drawn");
    assert.ok(await colourCount(page, "budget", "#c62828") > 20, "the gate and the gated sample are drawn");
    await assertReadableAxes(page);
    assert.notEqual(await text(page, "centre"), "(0.5000, -0.2500)", "the set has moved from x0");

    // The page did not start the session: the token field is shown, and used only for the reset.
    assert.ok(await page.isVisible("#token"), "a token field");
    await page.click("#reset");
    await page.waitForFunction(() => /token/.test(document.getElementById("message").textContent), null, WAIT);
    await page.fill("#token", "0".repeat(64));
    await page.click("#reset");
    await page.waitForFunction(() => /forbidden/.test(document.getElementById("message").textContent), null, WAIT);
    assert.notDeepEqual((await api(`/v1/sessions/${s.id}`)).latest.centre, model.x0, "a refused reset changed nothing");

    await page.fill("#token", s.token);
    await page.click("#reset");
    // The answer, the subscription's reset event and the estimate it carries: the model's x0, at last_t.
    await page.waitForFunction(() => /reset: .*t = 3\.00 s.*\(0\.5000, -0\.2500\)/.test(document.getElementById("message").textContent), null, WAIT);
    await page.waitForFunction(() => document.getElementById("centre").textContent === "(0.5000, -0.2500)", null, WAIT);
    await page.waitForFunction(() => (document.getElementById("state-0").marks || []).length === 1, null, WAIT);
    for (const p of ["state-0", "state-1", "budget"]) {
      assert.deepEqual(await page.$eval(`#${p}`, (c) => c.marks), [{ t: 3, kind: "reset" }], `the reset marked on ${p}`);
    }
    assert.ok(await page.isVisible("#resetkey"), "the legend names the reset's line");
    const info = await api(`/v1/sessions/${s.id}`);
    assert.deepEqual(info.latest.centre, model.x0);
    assert.equal(info.last_t, 3);

    // The session goes on from the restarted set.
    const later = oscillatorSamples(350).slice(300);
    await api(`/v1/sessions/${s.id}/samples`, { method: "POST", headers: auth, body: JSON.stringify(later) });
    await page.waitForFunction(() => document.getElementById("t").textContent === "3.50", null, WAIT);
    assert.ok(await colourCount(page, "state-0", "#ff7f0e") > 20, "the reset's line is drawn");
    assert.deepEqual(await page.$eval("#budget", (c) => c.marks), [{ t: 3, kind: "reset" }]);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("a simulation started from the page with diagnostics: the budget share drawn; Reset with the page's token", async () => {
  const page = await openPage();
  try {
    await page.fill("#speed", "0");
    await page.fill("#duration", "5");
    await page.check("#ident");
    await page.check("#diag");
    const id = await startFromPage(page, "#start");
    const session = await waitFinished(page, id);
    assert.equal(session.diagnostics, true, "the simulation has diagnostics");
    await page.waitForFunction(() => document.getElementById("t").textContent === "5.00", null, WAIT);
    assert.deepEqual(await visiblePlots(page), ["state-0", "state-1", "ellipse", "probs", "param", "term-0", "term-1", "budget"]);
    await page.waitForFunction(() => document.getElementById("budget").axes, null, WAIT);
    assert.ok(await colourCount(page, "budget", "#00838f") > 100, "the budget share is drawn");
    await assertReadableAxes(page);

    // The page holds the token of the simulation it started: no token field.
    assert.equal(await page.isVisible("#token"), false, "no token field");
    await page.click("#reset");
    await page.waitForFunction(() => (document.getElementById("state-0").marks || []).length === 1, null, WAIT);
    assert.deepEqual(await page.$eval("#state-0", (c) => c.marks), [{ t: 5, kind: "reset" }]);
    const latest = (await api(`/v1/sessions/${id}`)).latest;
    const x0 = session.model.x0 || [0.3, 0]; // the HTS's default centre
    assert.deepEqual(latest.centre, x0, "restarted at the model's x0");
    assert.equal(latest.t, 5);
    await page.waitForFunction((c) => document.getElementById("centre").textContent === c,
      `(${x0.map((v) => v.toFixed(4)).join(", ")})`, WAIT);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

/// The open session's points as the page holds them: [seq, t] each.
const points = (page) => page.evaluate(() => state.main.est.map((e) => [e.seq, e.t]));

test("a dropped subscriber socket is reopened after its last seq: every seq once, none missing", async () => {
  const model = { kind: "linear", a: [[0, 1], [-2, -0.4]], b1: [[0], [1]], b2: [[0], [1]], c: [[1, 0]],
                  q: [[100]], r: [[10]], p0: [[0.25, 0], [0, 0.25]], x0: [0.5, -0.25], d: 1, forgetting: 0.1 };
  const s = await post("/v1/sessions", { model, label: "dropped streams" });
  const auth = { "Content-Type": "application/json", Authorization: `Bearer ${s.token}` };
  const samples = oscillatorSamples(900);
  const send = (from, to) => api(`/v1/sessions/${s.id}/samples`, { method: "POST", headers: auth, body: JSON.stringify(samples.slice(from, to)) });
  await send(0, 100); // some history before the page opens
  const page = await openPage(`/?session=${s.id}`);
  try {
    await page.waitForFunction(() => state.main && state.main.ws && state.main.ws.readyState === 1, null, WAIT);
    // Batches keep coming while the page's socket is dropped four times; the
    // estimates produced while it is away come from the history.
    const drops = 4;
    for (let k = 0; k < drops; k++) {
      await send(100 + 200 * k, 150 + 200 * k);
      await page.evaluate(() => dashboard.dropStreams());
      await send(150 + 200 * k, 300 + 200 * k);
      await page.waitForFunction((n) => state.main.reconnects === n && state.main.ws && state.main.ws.readyState === 1, k + 1, WAIT);
      // Caught up from the history before the next drop: the server's history
      // (256) holds what came while away, not two rounds of it on a slow machine.
      await page.waitForFunction((n) => state.main.lastSeq === n, 300 + 200 * k, WAIT);
    }
    await page.waitForFunction(() => state.main.lastSeq === 900, null, WAIT);
    await page.waitForFunction(() => document.getElementById("t").textContent === "9.00", null, WAIT);
    const got = await points(page);
    assert.deepEqual(got.map((p) => p[0]), Array.from({ length: 900 }, (_, i) => i + 1), "every seq once, in order");
    assert.deepEqual(got.map((p) => p[1]), samples.map((x) => x.t));
    assert.equal(await text(page, "lagged"), "0", "nothing lost");
    // The page asks for the fields it draws only.
    const kept = await page.evaluate(() => Object.keys(state.main.est[500]).sort());
    for (const f of ["p", "axes", "semi_axes"]) assert.ok(!kept.includes(f), `no ${f} on the page`);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});

test("a late sample within the reorder window: each revision replaces its point", async () => {
  const model = { kind: "linear", a: [[0, 1], [-2, -0.4]], b1: [[0], [1]], b2: [[0], [1]], c: [[1, 0]],
                  q: [[100]], r: [[10]], p0: [[0.25, 0], [0, 0.25]], x0: [0.5, -0.25], d: 1, forgetting: 0.1 };
  const samples = oscillatorSamples(200);
  // The same samples in time order, to another session: what the page must end up showing.
  const ref = await post("/v1/sessions", { model, label: "in time" });
  const refAuth = { "Content-Type": "application/json", Authorization: `Bearer ${ref.token}` };
  const expected = await api(`/v1/sessions/${ref.id}/samples`, { method: "POST", headers: refAuth, body: JSON.stringify(samples) });
  const s = await post("/v1/sessions", { model, label: "late samples", reorder_window: 1 });
  assert.equal(s.reorder_window, 1);
  const auth = { "Content-Type": "application/json", Authorization: `Bearer ${s.token}` };
  const send = (list) => api(`/v1/sessions/${s.id}/samples`, { method: "POST", headers: auth, body: JSON.stringify(list) });
  // Sample 150 (t = 1.5) withheld: the page draws 199 points.
  await send(samples.slice(0, 149));
  const page = await openPage(`/?session=${s.id}`);
  try {
    await page.waitForFunction(() => state.main && state.main.ws && state.main.ws.readyState === 1, null, WAIT);
    await send(samples.slice(150));
    await page.waitForFunction(() => state.main.lastSeq === 199, null, WAIT);
    const before = await points(page);
    assert.equal(before.length, 199);
    const shown = await pixels(page, "state-0");
    // It comes late: its own estimate (seq 200), then the 50 after it revised (seqs 201 ... 250).
    const [own] = await send([samples[149]]);
    assert.equal(own.seq, 200);
    await page.waitForFunction(() => state.main.lastSeq === 250, null, WAIT);
    const after = await page.evaluate(() => state.main.est.map((e) => ({ seq: e.seq, revises: e.revises, t: e.t, centre: e.centre, bounds: e.bounds })));
    assert.equal(after.length, 200, "one point per sample: the revisions replaced theirs");
    assert.deepEqual(after.map((e) => e.t), samples.map((x) => x.t), "in time order, the late one in its place");
    assert.equal(after[149].seq, 200);
    for (let k = 150; k < 200; k++) {
      assert.equal(after[k].seq, 201 + k - 150);
      assert.equal(after[k].revises, before[k - 1][0], `the revision of t = ${after[k].t} replaced the point of the seq it revises`);
    }
    assert.equal(await page.evaluate(() => state.main.revised), 50);
    // The points are those of the samples in time order.
    after.forEach((e, k) => {
      assert.deepEqual([e.centre, e.bounds], [expected[k].centre, expected[k].bounds], `t = ${e.t}`);
    });
    await page.waitForFunction((old) => document.getElementById("state-0").toDataURL() !== old, shown, WAIT);
    assert.deepEqual(page.errors, [], "no errors on the page");
  } finally {
    await page.close();
  }
});
