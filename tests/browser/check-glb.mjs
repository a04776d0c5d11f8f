// Checks the .glb files of a results folder with an independent reader, the Khronos glTF
// validator (npm gltf-validator): no errors; its vertex and triangle counts equal those of the
// same states' PLY files (beams_<state>.ply, plus target_surface.ply for a deployed state, whose
// model carries the target surface; the initial design's deployed state counts as the deployed
// one); and the beam mesh has the attributes the viewer and other
// tools rely on (POSITION, COLOR_0, _VON_MISES, _FAMILY, and _TARGET_DISTANCE for a
// deployed state with a target surface).
//
// Usage: node tests/browser/check-glb.mjs RESULTS_DIR [RESULTS_DIR …]
import fs from "node:fs";
import path from "node:path";
import validator from "gltf-validator";

const dirs = process.argv.slice(2);
if (dirs.length === 0) {
  console.error("usage: node check-glb.mjs RESULTS_DIR [RESULTS_DIR …]");
  process.exit(2);
}

let failures = 0;
let checked = 0;
for (const dir of dirs) {
  const files = fs.readdirSync(dir).filter((f) => f.endsWith(".glb")).sort();
  if (files.length === 0) {
    console.error(`FAIL ${dir}: no .glb files`);
    failures++;
  }
  for (const file of files) {
    const problems = await checkGlb(path.join(dir, file));
    checked++;
    if (problems.length > 0) {
      failures++;
      console.error(`FAIL ${path.join(dir, file)}`);
      for (const p of problems) console.error(`  - ${p}`);
    }
  }
}
console.log(`${checked} .glb files checked with the Khronos glTF validator ${validator.version()}, ${failures} failed`);
process.exit(failures === 0 ? 0 : 1);

/** Vertex and face counts from a PLY header. */
function plyCounts(file) {
  const head = fs.readFileSync(file).subarray(0, 4096).toString("latin1");
  const end = head.indexOf("end_header");
  if (end < 0) throw new Error(`${file}: no PLY header`);
  const count = (element) => {
    const m = head.slice(0, end).match(new RegExp(`element ${element} (\\d+)`));
    return m ? Number(m[1]) : 0;
  };
  return { vertices: count("vertex"), triangles: count("face") };
}

/** The JSON chunk of a GLB, parsed here (not by the validator). */
function glbJson(bytes) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (view.getUint32(0, true) !== 0x46546c67) throw new Error("not a GLB file");
  const length = view.getUint32(12, true);
  if (view.getUint32(16, true) !== 0x4e4f534a) throw new Error("the first chunk is not JSON");
  return JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + length)));
}

async function checkGlb(file) {
  const problems = [];
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, { uri: path.basename(file), format: "glb", maxIssues: 0 });
  const { numErrors, numWarnings, numInfos, messages } = report.issues;
  for (const m of messages.filter((m) => m.severity === 0).slice(0, 10)) {
    problems.push(`validator error ${m.code} at ${m.pointer}: ${m.message}`);
  }
  for (const m of messages.filter((m) => m.severity > 0).slice(0, 5)) {
    console.log(`  ${["error", "warning", "info", "hint"][m.severity]} ${m.code} at ${m.pointer}: ${m.message}`);
  }
  const state = path.basename(file, ".glb").replace(/^beams_/, "");
  const dir = path.dirname(file);
  // The initial design's deployed state has no PLY of its own; it has the optimised design's
  // beams (same rods, segments and cross-section), so the same counts.
  const plyState = state === "initial_deployed" ? "deployed" : state;
  const expected = plyCounts(path.join(dir, `beams_${plyState}.ply`));
  const deployed = state !== "flat";
  const surfacePly = path.join(dir, "target_surface.ply");
  const withSurface = deployed && fs.existsSync(surfacePly);
  if (withSurface) {
    const s = plyCounts(surfacePly);
    expected.vertices += s.vertices;
    expected.triangles += s.triangles;
  }
  const info = report.info;
  if (info.totalVertexCount !== expected.vertices) {
    problems.push(`${info.totalVertexCount} vertices, the PLY files have ${expected.vertices}`);
  }
  if (info.totalTriangleCount !== expected.triangles) {
    problems.push(`${info.totalTriangleCount} triangles, the PLY files have ${expected.triangles}`);
  }
  const json = glbJson(bytes);
  const beams = json.meshes.find((m) => m.name.endsWith("beams"));
  const want = ["POSITION", "COLOR_0", "_VON_MISES", "_FAMILY"];
  if (withSurface) want.push("_TARGET_DISTANCE");
  if (!beams) {
    problems.push("no beam mesh");
  } else {
    const have = Object.keys(beams.primitives[0].attributes);
    for (const a of want) if (!have.includes(a)) problems.push(`beam mesh without ${a} (has ${have.join(", ")})`);
  }
  if (withSurface && !json.meshes.some((m) => m.name === "target surface")) problems.push("no target surface mesh");
  console.log(
    `${file}: ${numErrors} errors, ${numWarnings} warnings, ${numInfos} infos; ${info.totalVertexCount} vertices, ${info.totalTriangleCount} triangles; meshes ${json.meshes.map((m) => m.name).join(" + ")}`
  );
  return problems;
}
