// The dashboard in a real browser: Debian's Chromium driven by playwright-core.
// Opens the page against a running server (SVED_URL), starts a simulation from
// the page, checks that every plot draws and updates, that the numbers shown
// match the API, and saves a screenshot (SCREENSHOT, default dashboard.png).
import { test } from "node:test";
import assert from "node:assert/strict";
import { chromium } from "playwright-core";

const URL = process.env.SVED_URL || "http://127.0.0.1:8080";
const SHOT = process.env.SCREENSHOT || "dashboard.png";

async function api(path, opts) {
  const r = await fetch(URL + path, opts);
  return r.status === 204 ? null : r.json();
}

/// A cheap fingerprint of a canvas: its pixels as a data URL.
const pixels = (page, id) => page.$eval(`#${id}`, (c) => c.toDataURL());

test("dashboard draws a live simulation and shows the API's numbers", async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(URL + "/");
    await page.waitForLoadState("networkidle");

    // Start a simulation from the page: 65 kg, identification on, real time.
    const before = new Set((await api("/v1/sessions")).map?.((s) => s.id) ?? []);
    await page.fill("#mass", "65");
    await page.fill("#speed", "1");
    await page.check("#ident");
    await page.click("#start");
    await page.waitForFunction(() => Number(document.getElementById("count").textContent) > 50, null, { timeout: 20000 });
    const id = await page.$eval("#session", (s) => s.value);
    assert.ok(!before.has(id), "the new simulation is selected");

    // Every plot draws, and keeps changing as estimates arrive.
    const plots = ["theta", "thetadot", "ellipse", "probs", "kalpha", "kbeta"];
    const first = {};
    for (const p of plots) first[p] = await pixels(page, p);
    await page.waitForTimeout(1500);
    for (const p of plots) assert.notEqual(await pixels(page, p), first[p], `plot ${p} did not update`);

    // The numbers shown are the API's: stop on the latest, compare with GET /v1/sessions/{id}.
    const shown = await page.evaluate(() => ({
      t: document.getElementById("t").textContent,
      centre: document.getElementById("centre").textContent,
      realizable: document.getElementById("realizable").textContent,
      verifiable: document.getElementById("verifiable").textContent,
    }));
    const hist = await api(`/v1/sessions/${id}/estimates?limit=1000`);
    const list = Array.isArray(hist) ? hist : hist.estimates;
    const match = list.find((e) => e.t.toFixed(2) === shown.t);
    assert.ok(match, `t = ${shown.t} shown on the page is in the session's history`);
    assert.equal(shown.centre, `(${match.centre[0].toFixed(4)}, ${match.centre[1].toFixed(4)})`);
    assert.equal(shown.realizable, match.realizable ? "realizable" : "not realizable");
    assert.equal(shown.verifiable, match.verifiable ? "verifiable" : "not verifiable");

    await page.screenshot({ path: SHOT, fullPage: true });
    assert.deepEqual(errors, [], "no errors on the page");
  } finally {
    await browser.close();
  }
});
