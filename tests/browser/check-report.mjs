// Opens each report.html given on the command line in headless Chromium, from disk as a user
// would, and checks that:
//   - the page logs no console error, throws no uncaught exception and no request fails;
//   - every link and every image, script and style sheet it references resolves to a file, and
//     every image decoded;
//   - the interactive 3D view rendered, driven through its own controls: for every model
//     (deployed, initial, flat) and every colour mode it offers, with the target surface
//     hidden, the WebGL canvas shows strongly coloured beam pixels, and within a model each
//     mode draws a different picture; the modes offered are at least stress and family, and
//     distance to the target on deployed models when the folder has target_surface.ply;
// then writes the page's screenshot beside it (report.png).
//
// Usage: node tests/browser/check-report.mjs [--require-viewer] path/to/report.html [more…]
// --require-viewer fails a report without the 3D view (a job with meshes, report and viewer on).
// CHROMIUM overrides the browser (default /usr/bin/chromium).
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL, fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const args = process.argv.slice(2);
const requireViewer = args.includes("--require-viewer");
const reports = args.filter((a) => a !== "--require-viewer");
if (reports.length === 0) {
  console.error("usage: node check-report.mjs [--require-viewer] REPORT.html [REPORT.html …]");
  process.exit(2);
}
/** How long the 3D view may take to load its models (software WebGL on a busy 2-core host). */
const LOAD_TIMEOUT_MS = 120000;

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: [
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    // WebGL without a GPU: SwiftShader, which recent Chromium only enables on request.
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
  ],
});

let failures = 0;
for (const report of reports) {
  const problems = await checkReport(path.resolve(report));
  if (problems.length > 0) {
    failures++;
    console.error(`FAIL ${report}`);
    for (const p of problems) console.error(`  - ${p}`);
  }
}
await browser.close();
process.exit(failures === 0 ? 0 : 1);

async function checkReport(file) {
  const problems = [];
  if (!fs.existsSync(file)) return [`${file} does not exist`];
  const page = await browser.newPage({ viewport: { width: 1200, height: 900 } });
  page.on("console", (msg) => {
    if (msg.type() === "error") problems.push(`console error: ${msg.text()}`);
  });
  page.on("pageerror", (err) => problems.push(`uncaught exception: ${err.message}`));
  page.on("requestfailed", (req) => problems.push(`request failed: ${req.url()} (${req.failure()?.errorText})`));
  await page.goto(pathToFileURL(file).href, { waitUntil: "load" });

  // Every reference of the page resolves to a file of the results folder.
  const refs = await page.evaluate(() =>
    [
      ...[...document.querySelectorAll("a[href]")].map((e) => e.href),
      ...[...document.querySelectorAll("img[src], script[src]")].map((e) => e.src),
      ...[...document.querySelectorAll("link[href]")].map((e) => e.href),
    ]
  );
  for (const ref of refs) {
    const url = new URL(ref);
    if (url.protocol !== "file:") {
      problems.push(`reference outside the results folder: ${ref}`);
      continue;
    }
    const target = fileURLToPath(url);
    if (!fs.existsSync(target)) problems.push(`broken reference: ${path.relative(path.dirname(file), target)}`);
  }
  const brokenImages = await page.evaluate(() =>
    [...document.images].filter((i) => !(i.complete && i.naturalWidth > 0)).map((i) => i.getAttribute("src"))
  );
  for (const src of brokenImages) problems.push(`image did not load: ${src}`);

  // The 3D view: rendered, non-blank in every colour mode, and the modes differ.
  const hasViewer = await page.evaluate(() => !!document.getElementById("cshell-canvas"));
  if (!hasViewer && requireViewer) problems.push("no 3D view");
  let rendered = 0;
  if (hasViewer) {
    try {
      await page.evaluate(
        (ms) =>
          Promise.race([
            window.cshellView.ready,
            new Promise((_, reject) => setTimeout(() => reject(new Error(`not ready after ${ms} ms`)), ms)),
          ]),
        LOAD_TIMEOUT_MS
      );
      const hasTarget = fs.existsSync(path.join(path.dirname(file), "target_surface.ply"));
      const models = await page.$$eval("#cshell-model option", (os) => os.map((o) => o.value));
      if (models.length === 0) problems.push("the 3D view offers no model");
      const surface = await page.$("#cshell-surface");
      for (const model of models) {
        await page.selectOption("#cshell-model", model);
        if (!(await surface.isDisabled())) await surface.uncheck();
        const modes = await page.$$eval("#cshell-colour option", (os) =>
          os.filter((o) => !o.disabled).map((o) => o.value)
        );
        const needed = ["stress", "family"];
        if (hasTarget && model !== "flat") needed.push("deviation");
        for (const m of needed) {
          if (!modes.includes(m)) problems.push(`model ${model}: no colour mode ${m} (offers ${modes.join(", ")})`);
        }
        const pictures = [];
        for (const mode of modes) {
          await page.selectOption("#cshell-colour", mode);
          const shot = await page.evaluate(() => window.cshellView.nonBlankPixels());
          if (shot.coloured < 0.005 * shot.total) {
            problems.push(
              `model ${model}, colour ${mode}: the beams are not drawn (${shot.coloured} coloured pixels of ${shot.total})`
            );
          }
          pictures.push([mode, shot.signature]);
          rendered++;
        }
        for (let i = 1; i < pictures.length; i++) {
          if (pictures[i][1] === pictures[0][1]) {
            problems.push(`model ${model}: colour modes ${pictures[0][0]} and ${pictures[i][0]} draw the same picture`);
          }
        }
        if (!(await surface.isDisabled())) await surface.check();
      }
      // The screenshot shows the first model as the page opens it.
      if (models.length > 0) {
        await page.selectOption("#cshell-model", models[0]);
        await page.selectOption("#cshell-colour", "stress");
      }
    } catch (e) {
      problems.push(`the 3D view did not load: ${e.message}`);
    }
  }
  const png = path.join(path.dirname(file), "report.png");
  await page.screenshot({ path: png, fullPage: true });
  await page.close();
  console.log(
    `${path.relative(process.cwd(), file)}: ${refs.length} references, 3D view ${hasViewer ? `drawn in ${rendered} model × colour combinations` : "absent"}, screenshot ${path.relative(process.cwd(), png)}`
  );
  return problems;
}
