// Drives the dashboard of a running `rpl fleet up` in headless Chromium (playwright-core) and
// checks what it shows against the actors' own /metrics. Run by tests/web_dashboard_test.cc:
//   node web_dashboard_test.js PLAYWRIGHT_CORE_DIR CHROMIUM FLEET_JSON VEHICLES SCREENSHOT
// Exit 0 when every check passed; otherwise a message on stderr and exit 1. Prints a JSON
// summary of what it read on stdout.
"use strict";
const fs = require("fs");

const [playwrightDir, chromiumPath, fleetJsonPath, vehiclesArg, screenshotPath] =
    process.argv.slice(2);
const { chromium } = require(playwrightDir);
const vehicles = Number(vehiclesArg);
const sleep = ms => new Promise(r => setTimeout(r, ms));

function fail(message) {
  console.error("web_dashboard_test.js: " + message);
  process.exitCode = 1;
  throw new Error(message);
}

// {vehicle: value} of one metric over every actor's /metrics.
async function actorMetric(fleet, name) {
  const out = {};
  for (const a of fleet.actors) {
    const text = await (await fetch(`http://${a.metrics}/metrics`)).text();
    const re = new RegExp(`^${name}\\{([^}]*)\\} (\\S+)$`, "gm");
    for (const m of text.matchAll(re)) {
      const v = /vehicle="([^"]*)"/.exec(m[1]);
      if (v) out[v[1]] = Number(m[2]);
    }
  }
  return out;
}

// {vehicle: {field: text}} of the table as shown.
async function shownTable(page) {
  return page.$$eval("#vehicles td[data-field]", tds => {
    const t = {};
    for (const td of tds) (t[td.dataset.vehicle] ||= {})[td.dataset.field] = td.textContent;
    return t;
  });
}

async function main() {
  const fleet = JSON.parse(fs.readFileSync(fleetJsonPath, "utf8"));
  if (!fleet.dashboard) fail(`${fleetJsonPath} has no dashboard address`);
  const browser = await chromium.launch({
    executablePath: chromiumPath, headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
  });
  const summary = { dashboard: fleet.dashboard };
  try {
    const page = await browser.newPage({ viewport: { width: 1100, height: 900 } });
    const errors = [];
    page.on("pageerror", e => errors.push(String(e)));
    // The page loads nothing but itself and /api/fleet.
    const requests = [];
    page.on("request", r => requests.push(r.url()));
    await page.goto(fleet.dashboard, { waitUntil: "load" });

    // Every vehicle in the table with a running MPG (each has finished a drive).
    await page.waitForFunction(n => {
      const cells = [...document.querySelectorAll('#vehicles td[data-field="running_mpg"]')];
      return cells.length === n && cells.every(c => c.dataset.value !== undefined);
    }, vehicles, { timeout: 150000, polling: 250 });

    // The running MPG shown per vehicle equals the actor's metric (3 decimals), at some poll:
    // values move at each drive's end, so poll until each vehicle has agreed once.
    const agreed = {};
    let last = {};
    const deadline = Date.now() + 90000;
    while (Object.keys(agreed).length < vehicles && Date.now() < deadline) {
      const shown = await shownTable(page);
      const metric = await actorMetric(fleet, "rpl_vehicle_running_mpg");
      last = { shown, metric };
      for (const [v, fields] of Object.entries(shown)) {
        if (metric[v] === undefined) continue;
        if (fields.running_mpg === metric[v].toFixed(3)) agreed[v] = fields.running_mpg;
      }
      if (Object.keys(agreed).length < vehicles) await sleep(500);
    }
    if (Object.keys(agreed).length !== vehicles) {
      fail(`running MPG shown never matched the actors' metrics for every vehicle: agreed ` +
           `${JSON.stringify(agreed)}, last ${JSON.stringify(last)}`);
    }
    summary.running_mpg = agreed;

    // Baseline MPG (fixed at start-up) must match exactly; policy versions are in range.
    const shown = await shownTable(page);
    const baseline = await actorMetric(fleet, "rpl_vehicle_baseline_mpg");
    for (const [v, b] of Object.entries(baseline)) {
      if (!shown[v]) fail(`vehicle ${v} of the metrics is not in the table`);
      if (shown[v].baseline_mpg !== b.toFixed(3)) {
        fail(`${v}: baseline shown ${shown[v].baseline_mpg}, metric ${b}`);
      }
    }
    const learnerText = await (await fetch(`http://${fleet.learner.metrics}/metrics`)).text();
    const learnerVersion = Number(/^rpl_learner_policy_version (\S+)$/m.exec(learnerText)[1]);
    const shownLearner = Number(await page.textContent("#learner-version"));
    if (!(shownLearner >= 0 && shownLearner <= learnerVersion)) {
      fail(`learner version shown ${shownLearner}, metric now ${learnerVersion}`);
    }
    for (const [v, f] of Object.entries(shown)) {
      const pv = Number(f.policy_version);
      if (!(pv >= 0 && pv <= learnerVersion)) fail(`${v}: policy version shown ${f.policy_version}`);
    }
    // Fleet MPG is the mean of the running MPG shown.
    const fleetMpg = Number(await page.textContent("#fleet-running-mpg"));
    const mean = Object.values(shown).reduce((s, f) => s + Number(f.running_mpg), 0) / vehicles;
    if (!(Math.abs(fleetMpg - mean) < 0.01)) fail(`fleet MPG ${fleetMpg}, mean of rows ${mean}`);
    summary.fleet_mpg = fleetMpg;
    summary.learner_version = shownLearner;

    // The learning curve is drawn once an evaluation drive is in the history ("attached": a
    // level curve, every evaluation at the same MPG, is a horizontal path, which Playwright
    // counts as hidden for its empty bounding box).
    await page.waitForSelector("#curve-line", { state: "attached", timeout: 90000 });
    summary.curve_points = Number(await page.getAttribute("#curve-line", "data-points"));
    const gains = await page.$$eval('#vehicles td[data-field="gain_pct"]',
                                    tds => tds.map(t => t.textContent));
    summary.gains = gains;

    await page.screenshot({ path: screenshotPath, fullPage: true });
    const foreign = requests.filter(u => !u.startsWith(fleet.dashboard));
    if (foreign.length) fail(`the page requested other addresses: ${foreign.join(", ")}`);
    if (errors.length) fail(`JavaScript errors on the page: ${errors.join("; ")}`);
    console.log(JSON.stringify(summary));
  } finally {
    await browser.close();
  }
}

main().catch(e => {
  if (!process.exitCode) console.error("web_dashboard_test.js: " + (e && e.stack || e));
  process.exit(1);
});
