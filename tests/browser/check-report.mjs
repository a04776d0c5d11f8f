// Opens each report.html given on the command line in headless Chromium, from disk as a user
// would, and checks that:
//   - the page logs no console error, throws no uncaught exception and no request fails;
//   - every link and every image, script and style sheet it references resolves to a file, and
//     every image decoded;
//   - the interactive 3D view rendered: the WebGL canvas has non-background pixels in every
//     colour mode, and switching the mode changes the picture;
// then writes the page's screenshot beside it (report.png).
//
// Usage: node tests/browser/check-report.mjs path/to/report.html [more reports…]
// CHROMIUM overrides the browser (default /usr/bin/chromium).
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL, fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const reports = process.argv.slice(2);
if (reports.length === 0) {
  console.error("usage: node check-report.mjs REPORT.html [REPORT.html …]");
  process.exit(2);
}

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
  let rendered = 0;
  if (hasViewer) {
    try {
      await page.evaluate(() => window.cshellView.ready);
      const modes = await page.evaluate(() =>
        [...document.querySelectorAll("#cshell-colour option")].filter((o) => !o.disabled).map((o) => o.value)
      );
      const pictures = [];
      for (const mode of modes) {
        const shot = await page.evaluate((m) => {
          window.cshellView.setColour(m);
          return window.cshellView.nonBlankPixels();
        }, mode);
        if (shot.nonBlank < 0.01 * shot.total) {
          problems.push(`the 3D view is blank in colour mode ${mode}: ${shot.nonBlank} of ${shot.total} pixels drawn`);
        }
        pictures.push([mode, shot.signature]);
        rendered++;
      }
      for (let i = 1; i < pictures.length; i++) {
        if (pictures[i][1] === pictures[0][1]) {
          problems.push(`colour modes ${pictures[0][0]} and ${pictures[i][0]} draw the same picture`);
        }
      }
      await page.evaluate((m) => window.cshellView.setColour(m), modes[0]);
    } catch (e) {
      problems.push(`the 3D view did not load: ${e.message}`);
    }
  }
  const png = path.join(path.dirname(file), "report.png");
  await page.screenshot({ path: png, fullPage: true });
  await page.close();
  console.log(
    `${path.relative(process.cwd(), file)}: ${refs.length} references, 3D view ${hasViewer ? `rendered in ${rendered} colour modes` : "absent"}, screenshot ${path.relative(process.cwd(), png)}`
  );
  return problems;
}
