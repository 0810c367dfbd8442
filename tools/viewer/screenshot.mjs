// One screenshot of Rerun's web viewer in headless Chromium (software WebGL2), taken once the viewer says it is ready.
//
//   node screenshot.mjs URL OUT.png [--width 1600] [--height 1000] [--timeout 180]
//
// Ready: the viewer's own state (viewer_state.mjs) has the recording with data on every timeline, nothing loading and
// its views, unchanged over three polls; then the page is shot every second until two shots in a row are the same
// bytes (the images decode and the panels draw after the data arrives). Prints one JSON line: the views, each with
// the viewer's reports on it (errors, warnings), the timelines, the error notifications the page logged, the seconds.
import chromium from "@sparticuz/chromium";
import puppeteer from "puppeteer-core";
import { createHash } from "node:crypto";
import { writeFileSync } from "node:fs";
import { waitForRerunReady } from "./viewer_state.mjs";

const args = process.argv.slice(2);
const option = (name, fallback) => {
  const at = args.indexOf(`--${name}`);
  return at >= 0 ? Number(args[at + 1]) : fallback;
};
const [url, out] = args;
if (!url || !out) {
  console.error("usage: node screenshot.mjs URL OUT.png [--width W] [--height H] [--timeout S]");
  process.exit(2);
}
const width = option("width", 1600), height = option("height", 1000), timeoutMs = 1000 * option("timeout", 180);
const began = Date.now();
const browser = await puppeteer.launch({
  args: chromium.args,
  executablePath: await chromium.executablePath(),
  headless: "shell",
  defaultViewport: { width, height },
});
const errors = [];
try {
  const page = await browser.newPage();
  page.on("console", (message) => {
    if (message.type() === "error") errors.push(message.text().slice(0, 300));
  });
  page.on("pageerror", (error) => errors.push(String(error).slice(0, 300)));
  await page.goto(url, { waitUntil: "domcontentloaded", timeout: timeoutMs });
  const state = await waitForRerunReady(page, { timeoutMs });
  let previous = null, shot = null;
  while (Date.now() - began < timeoutMs) {
    shot = await page.screenshot({ type: "png" });
    const digest = createHash("sha256").update(shot).digest("hex");
    if (digest === previous) break;
    previous = digest;
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
  writeFileSync(out, shot);
  const bigints = (_, value) => (typeof value === "bigint" ? value.toString() : value);
  const recording = state.recordings.find((r) => r.store_id === state.active_store_id);
  console.log(
    JSON.stringify(
      {
        out,
        seconds: (Date.now() - began) / 1000,
        stable: previous !== null && shot !== null,
        views: state.views.map((v) => ({ name: v.name, class: v.class, origin: v.origin, visible: v.visible, reports: v.reports })),
        timelines: recording ? recording.timelines : [],
        errors,
      },
      bigints,
    ),
  );
} finally {
  await browser.close();
}
