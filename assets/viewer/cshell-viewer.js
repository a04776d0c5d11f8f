// The interactive 3D view of report.html: orbits and zooms the job's .glb models (embedded by
// viewer_models.js as base64, because browsers refuse to fetch files next to a page opened
// from disk) with three.js, and recolours the beams by von Mises stress, distance to the
// target surface or family from the models' custom vertex attributes.
//
// window.cshellView exposes the state for the browser test: `ready` (a promise), `setColour`,
// `setModel` and `nonBlankPixels` (renders, counts the pixels that differ from the background
// and the strongly coloured ones, and returns a checksum of the picture).
(function () {
  "use strict";
  const data = window.CSHELL_VIEWER;
  const canvas = document.getElementById("cshell-canvas");
  const status = document.getElementById("cshell-status");
  const legend = document.getElementById("cshell-legend");
  const modelSelect = document.getElementById("cshell-model");
  const colourSelect = document.getElementById("cshell-colour");
  const surfaceBox = document.getElementById("cshell-surface");
  const BACKGROUND = 0xffffff;

  function fail(message) {
    status.textContent = "The 3D view could not be shown: " + message;
    console.error("cshell viewer: " + message);
  }

  if (!data || !canvas || typeof THREE === "undefined" || !THREE.GLTFLoader || !THREE.OrbitControls) {
    fail("its scripts or model data did not load");
    window.cshellView = { ready: Promise.reject(new Error("not loaded")) };
    return;
  }

  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    fail("this browser offers no WebGL (" + e.message + ")");
    window.cshellView = { ready: Promise.reject(e) };
    return;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.outputEncoding = THREE.sRGBEncoding;
  renderer.setClearColor(BACKGROUND, 1);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x555566, 0.9));
  const sun = new THREE.DirectionalLight(0xffffff, 0.8);
  sun.position.set(1, 2, 1.5);
  scene.add(sun);
  const camera = new THREE.PerspectiveCamera(35, 1, 0.001, 1000);
  const controls = new THREE.OrbitControls(camera, canvas);
  controls.enableDamping = false;
  controls.addEventListener("change", render);

  const loaded = {}; // key → { root, beams: [Mesh], surfaces: [Mesh], model }
  let current = null;
  // The colouring the user asked for; a model without that field shows stress until the user
  // switches to a model that has it again.
  let requested = "stress";

  function resize() {
    const width = canvas.clientWidth || 900;
    const height = canvas.clientHeight || 560;
    renderer.setSize(width, height, false);
    camera.aspect = width / height;
    camera.updateProjectionMatrix();
  }

  function render() {
    renderer.render(scene, camera);
  }

  function decode(base64) {
    const bytes = atob(base64);
    const out = new Uint8Array(bytes.length);
    for (let i = 0; i < bytes.length; i++) out[i] = bytes.charCodeAt(i);
    return out.buffer;
  }

  function srgbToLinear(c) {
    const s = c / 255;
    return s <= 0.04045 ? s / 12.92 : Math.pow((s + 0.055) / 1.055, 2.4);
  }

  function mapColour(anchors, t) {
    t = Number.isFinite(t) ? Math.min(1, Math.max(0, t)) : 0;
    const x = t * (anchors.length - 1);
    const i = Math.min(Math.floor(x), anchors.length - 2);
    const f = x - i;
    return [0, 1, 2].map((c) => anchors[i][c] + f * (anchors[i + 1][c] - anchors[i][c]));
  }

  function hex(rgb) {
    return "#" + rgb.map((v) => Math.round(v).toString(16).padStart(2, "0")).join("");
  }

  function load(model) {
    return new Promise((resolve, reject) => {
      new THREE.GLTFLoader().parse(
        decode(model.glb),
        "",
        (gltf) => {
          const entry = { root: gltf.scene, beams: [], surfaces: [], model: model };
          // A shell computed as a bowl stands on its rim: half a turn about x, as the static
          // views draw it (glTF's y is the project's z).
          if (model.turnedOver) gltf.scene.rotation.x = Math.PI;
          gltf.scene.traverse((o) => {
            if (!o.isMesh) return;
            if (o.geometry.attributes.color) {
              // Flat shading: the files carry no normals (a rectangular beam has sharp edges).
              o.material = new THREE.MeshStandardMaterial({
                vertexColors: true,
                roughness: 0.8,
                metalness: 0,
                flatShading: true,
              });
              entry.beams.push(o);
            } else {
              entry.surfaces.push(o);
            }
          });
          resolve(entry);
        },
        (err) => reject(err)
      );
    });
  }

  function fieldOf(model, key) {
    return model.fields.find((f) => f.key === key);
  }

  function setColour(key) {
    if (!current) return;
    requested = key;
    showColour();
  }

  function showColour() {
    const field = fieldOf(current.model, requested) || current.model.fields[0];
    colourSelect.value = field.key;
    for (const mesh of current.beams) {
      const values = mesh.geometry.attributes[field.attribute];
      const colour = mesh.geometry.attributes.color;
      if (!values || !colour) continue;
      for (let i = 0; i < colour.count; i++) {
        const v = values.getX(i);
        const rgb =
          field.key === "family"
            ? data.families[Math.min(1, Math.max(0, Math.round(v)))]
            : mapColour(data.maps[field.map], (v - field.min) / (field.max - field.min));
        colour.setXYZ(i, srgbToLinear(rgb[0]), srgbToLinear(rgb[1]), srgbToLinear(rgb[2]));
      }
      colour.needsUpdate = true;
    }
    drawLegend(field);
    render();
  }

  function drawLegend(field) {
    legend.textContent = "";
    if (field.key === "family") {
      ["family A", "family B"].forEach((name, i) => {
        const item = document.createElement("span");
        item.className = "swatch";
        item.style.borderColor = hex(data.families[i]);
        item.textContent = name;
        legend.appendChild(item);
      });
      return;
    }
    const anchors = data.maps[field.map];
    const bar = document.createElement("span");
    bar.className = "bar";
    bar.style.background = "linear-gradient(to right, " + anchors.map(hex).join(", ") + ")";
    const lo = document.createElement("span");
    lo.textContent = field.min.toPrecision(3);
    const hi = document.createElement("span");
    hi.textContent = field.max.toPrecision(3) + " " + field.unit;
    const title = document.createElement("span");
    title.textContent = field.label + ":";
    legend.append(title, lo, bar, hi);
  }

  function frame(root) {
    const box = new THREE.Box3().setFromObject(root);
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const r = sphere.radius > 0 ? sphere.radius : 1;
    // The bounding sphere is loose around a flat-ish shell: come a fifth closer than it needs.
    const d = (0.8 * r) / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2));
    // From where the static oblique view looks (35° azimuth, 30° elevation): the project's
    // (−0.497, −0.709, 0.5), i.e. glTF's y-up (x, z, −y).
    const dir = new THREE.Vector3(-0.497, 0.5, 0.709).normalize();
    camera.position.copy(sphere.center).addScaledVector(dir, d);
    camera.near = d / 100;
    camera.far = d * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(sphere.center);
    controls.update();
  }

  function setModel(key) {
    const entry = loaded[key];
    if (!entry) return;
    // Keep the user's camera between two deployed states (to compare them); frame anew for the
    // flat one, which lies elsewhere.
    const reframe = !current || (current.model.key === "flat") !== (key === "flat");
    if (current) scene.remove(current.root);
    current = entry;
    modelSelect.value = key;
    scene.add(entry.root);
    for (const s of entry.surfaces) s.visible = surfaceBox.checked;
    surfaceBox.disabled = entry.surfaces.length === 0;
    for (const option of colourSelect.options) {
      option.disabled = !fieldOf(entry.model, option.value);
    }
    if (reframe) frame(entry.root);
    showColour();
  }

  function nonBlankPixels() {
    render();
    const gl = renderer.getContext();
    const w = gl.drawingBufferWidth;
    const h = gl.drawingBufferHeight;
    const pixels = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    let count = 0;
    // Strongly coloured pixels: the beams' colour maps, not the pale translucent surface.
    let coloured = 0;
    // A checksum of the picture, to tell colourings apart.
    let signature = 0;
    for (let i = 0; i < pixels.length; i += 4) {
      const r = pixels[i];
      const g = pixels[i + 1];
      const b = pixels[i + 2];
      if (r < 250 || g < 250 || b < 250) count++;
      if (Math.max(r, g, b) - Math.min(r, g, b) > 40) coloured++;
      signature = (Math.imul(signature, 31) + r + 7 * g + 13 * b) | 0;
    }
    return { nonBlank: count, coloured: coloured, total: w * h, signature: signature };
  }

  for (const m of data.models) {
    const option = document.createElement("option");
    option.value = m.key;
    option.textContent = m.label;
    modelSelect.appendChild(option);
  }
  modelSelect.addEventListener("change", () => setModel(modelSelect.value));
  colourSelect.addEventListener("change", () => setColour(colourSelect.value));
  surfaceBox.addEventListener("change", () => {
    if (current) for (const s of current.surfaces) s.visible = surfaceBox.checked;
    render();
  });
  window.addEventListener("resize", () => {
    resize();
    render();
  });

  const ready = Promise.all(data.models.map(load)).then((entries) => {
    entries.forEach((e) => (loaded[e.model.key] = e));
    resize();
    setModel(data.models[0].key);
    status.textContent =
      "Drag to orbit, scroll to zoom, right-drag to pan. The models are also in " +
      data.models.map((m) => m.file).join(", ") +
      " (glTF 2.0, for Blender-class tools).";
    canvas.dataset.rendered = "1";
  });
  ready.catch((e) => fail("its model did not load (" + (e && e.message ? e.message : e) + ")"));
  window.cshellView = { ready: ready, setColour: setColour, setModel: setModel, nonBlankPixels: nonBlankPixels };
})();
