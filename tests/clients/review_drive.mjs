// Run by node: drive Debian's Chromium headless through playwright-core (Chromium's DevTools protocol)
// over a list of steps and print their results as JSON after "DRIVEN ".
// Usage: node review_drive.mjs <npm dir with playwright-core> <chromium> <steps.json>
// Steps: {goto}, {reload}, {wait: selector}, {eval: expression}, {shot: selector, path}, {fill: selector, value},
// {select: selector, value}, {click: selector}; each result is {ms (since the last goto), value?}.
import fs from "fs";
import path from "path";
import { pathToFileURL } from "url";

const [npmDir, chromium, stepsFile] = process.argv.slice(2);
const { chromium: browserType } = await import(pathToFileURL(path.join(npmDir, "node_modules/playwright-core/index.mjs")));
const steps = JSON.parse(fs.readFileSync(stepsFile, "utf8"));
// What Chromium needs on a closed network (no background connections), and WebGL on the CPU.
const args = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
  "--disable-component-update", "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"];
const browser = await browserType.launch({ executablePath: chromium, headless: true, args });
const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
const offMachine = [], errors = [];
page.on("request", (r) => { const u = new URL(r.url()); if (!["127.0.0.1", "localhost"].includes(u.hostname)) offMachine.push(r.url()); });
page.on("pageerror", (e) => errors.push(String(e)));
page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
const results = [];
let t0 = performance.now();
try {
  for (const step of steps) {
    let value = null;
    if (step.goto) { t0 = performance.now(); await page.goto(step.goto); }
    else if (step.reload) { t0 = performance.now(); await page.reload(); }
    else if (step.wait) await page.waitForSelector(step.wait, { timeout: step.timeout || 30000, state: step.state || "attached" });
    else if (step.eval) value = await page.evaluate(step.eval);
    else if (step.shot) await page.locator(step.shot).screenshot({ path: step.path });
    else if (step.page) await page.screenshot({ path: step.page });
    else if (step.fill) await page.fill(step.fill, step.value);
    else if (step.select) await page.selectOption(step.select, step.value);
    else if (step.click) await page.click(step.click);
    results.push({ ms: performance.now() - t0, value });
  }
} catch (error) {
  results.push({ error: String(error) });
}
await browser.close();
console.log("DRIVEN " + JSON.stringify({ results, offMachine, errors }));
