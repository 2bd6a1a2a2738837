#!/usr/bin/env node
// Drive the web app in headless Chromium (playwright-core, the system's Chromium; no browser
// download): load the page, stylize one prompt, download the .glb. For tests/test_web_app.py and
// the figures of docs/web.md.
//
//   node clients/web/drive.mjs --url URL --out OUT.glb [--prompt TEXT] [--character NAME]
//        [--noise X_T.npy] [--variations N] [--screenshot PNG] [--chromium PATH] [--timeout-ms MS]
//        [--features FEATURES.json]   (the page's z, f_p and sampled features x)
//
// Prints one JSON object: {"timings": {"ready", "done"} (ms from navigation, the page's clock),
// "result": {"names", "nearest", "shape"}, "status", "errors": [console errors]}. Exit 0 when the
// page reached "done" and the file was saved, 1 when the page failed (its message in "status"), 2 on
// bad usage.
import { writeFileSync } from "node:fs";
import { chromium } from "playwright-core";

function parseArgs(argv) {
  const a = { prompt: "an old man walking", chromium: "/usr/bin/chromium", timeoutMs: 300000 };
  const keys = { "--url": "url", "--out": "out", "--prompt": "prompt", "--character": "character", "--noise": "noise",
                 "--variations": "variations", "--screenshot": "screenshot", "--chromium": "chromium",
                 "--timeout-ms": "timeoutMs", "--features": "features" };
  for (let i = 0; i < argv.length; i += 2) {
    const k = keys[argv[i]];
    if (!k || i + 1 >= argv.length) throw new Error(`bad argument ${argv[i]}`);
    a[k] = argv[i + 1];
  }
  if (!a.url || !a.out) throw new Error("--url and --out are required");
  a.timeoutMs = Number(a.timeoutMs);
  return a;
}

async function waitState(page, states, timeout) {
  await page.waitForFunction((s) => s.includes(document.body.dataset.state), states, { timeout, polling: 50 });
  return page.evaluate(() => document.body.dataset.state);
}

async function main(argv) {
  let a;
  try { a = parseArgs(argv); } catch (e) { console.error(`drive: ${e.message}`); return 2; }
  const browser = await chromium.launch({ executablePath: a.chromium, headless: true,
                                          args: ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"] });
  const errors = [];
  const out = { timings: null, result: null, status: null, errors };
  try {
    const page = await browser.newPage({ viewport: { width: 1100, height: 620 }, acceptDownloads: true });
    page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
    page.on("pageerror", (e) => errors.push(String(e)));
    const url = new URL(a.url);
    if (a.character) url.searchParams.set("character", a.character);
    await page.goto(url.href);
    let st = await waitState(page, ["ready", "error"], a.timeoutMs);
    if (st === "ready") {
      if (a.noise) await page.setInputFiles("#noise", a.noise);
      if (a.variations) await page.fill("#variations", String(a.variations));
      await page.fill("#prompt", a.prompt);
      await page.click("#go");
      await page.waitForFunction(() => document.body.dataset.state !== "ready", null, { timeout: a.timeoutMs, polling: 20 });
      st = await waitState(page, ["done", "error"], a.timeoutMs);
    }
    out.status = await page.textContent("#status");
    out.timings = await page.evaluate(() => window.__motions.timings);
    out.result = await page.evaluate(() => window.__motions.result);
    if (st === "done" && a.features) {
      writeFileSync(a.features, JSON.stringify(await page.evaluate(() => window.__motions.features)));
    }
    if (st === "done") {
      const [dl] = await Promise.all([page.waitForEvent("download", { timeout: a.timeoutMs }), page.click("#download")]);
      await dl.saveAs(a.out);
      out.filename = dl.suggestedFilename();
      if (a.screenshot) {
        await page.waitForTimeout(700);  // a few frames of both clips
        await page.screenshot({ path: a.screenshot });
      }
    }
    console.log(JSON.stringify(out));
    return st === "done" ? 0 : 1;
  } finally {
    await browser.close();
  }
}

main(process.argv.slice(2)).then((rc) => process.exit(rc), (e) => {
  console.error(`drive: error: ${e && e.stack ? e.stack : e}`);
  process.exit(1);
});
