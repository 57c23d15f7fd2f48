// orthoglide-post report: the 3D view, the findings and the program listing (report/view3d.py
// writes the data; three.js r170 draws it). window.VIEW is what the browser tests read.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const D = JSON.parse(document.getElementById("scene-data").textContent);

function typed(b64, T) {
  const bin = atob(b64);
  const u = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
  return new T(u.buffer);
}

const box = document.getElementById("view3d");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(box.clientWidth, box.clientHeight);
box.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xffffff);
const camera = new THREE.PerspectiveCamera(40, box.clientWidth / box.clientHeight, 0.1, 1e6);
camera.up.set(0, 0, 1);                       // z up, as on the machine
const controls = new OrbitControls(camera, renderer.domElement);
scene.add(new THREE.AmbientLight(0xffffff, 0.55));
const sun = new THREE.DirectionalLight(0xffffff, 0.9);
sun.position.set(0.4, -0.5, 0.77);
scene.add(sun);

function boxEdges(lo, hi, color) {
  const g = new THREE.BoxGeometry(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  const e = new THREE.LineSegments(new THREE.EdgesGeometry(g), new THREE.LineBasicMaterial({ color }));
  e.position.set((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
  scene.add(e);
  return e;
}
if (D.cube) boxEdges(D.cube[0], D.cube[1], 0x000000);
if (D.stock) boxEdges(D.stock[0], D.stock[1], 0xff8c00);
if (D.fixture) boxEdges(D.fixture[0], D.fixture[1], 0x8b5a2b);

if (D.part) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(typed(D.part.xyz, Float32Array), 3));
  g.setIndex(new THREE.BufferAttribute(typed(D.part.tri, Uint32Array), 1));
  g.computeVertexNormals();
  const mesh = new THREE.Mesh(g, new THREE.MeshPhongMaterial({ color: 0xb8c2cc, side: THREE.DoubleSide,
    transparent: true, opacity: 0.55, depthWrite: false, polygonOffset: true, polygonOffsetFactor: 1 }));
  scene.add(mesh);
}

// ---- the path: feed moves coloured by the chosen quantity, rapids dashed red
const P = D.path;
let xyz = new Float32Array(0), lineOf = new Int32Array(0), times = new Float64Array(0);
const quantity = {};
let colours = null, pathGeom = null;
const bounds = new THREE.Box3();
if (P) {
  xyz = typed(P.xyz, Float32Array);
  lineOf = typed(P.line, Int32Array);
  times = new Float64Array(P.n);
  for (let i = 0; i < P.n; i++) times[i] = i * P.stride / P.rate_hz;
  times[P.n - 1] = P.t_last;
  quantity.speed = typed(P.speed, Float32Array);
  quantity.feed_ratio = typed(P.feed_ratio, Float32Array);
  quantity.binding = typed(P.binding, Uint8Array);
  quantity.kappa = typed(P.kappa, Float32Array);
  quantity.psi_min = typed(P.psi_min, Float32Array);
  const rapid = typed(P.rapid, Uint8Array);
  const feedIdx = [], rapidIdx = [];
  for (let i = 0; i + 1 < P.n; i++) (rapid[i] || rapid[i + 1] ? rapidIdx : feedIdx).push(i, i + 1);
  const pos = new THREE.BufferAttribute(xyz, 3);
  pathGeom = new THREE.BufferGeometry();
  pathGeom.setAttribute("position", pos);
  colours = new Float32Array(P.n * 3);
  pathGeom.setAttribute("color", new THREE.BufferAttribute(colours, 3));
  pathGeom.setIndex(feedIdx);
  scene.add(new THREE.LineSegments(pathGeom, new THREE.LineBasicMaterial({ vertexColors: true })));
  // dashes need a geometry of its own segments (not indexed)
  const rp = new Float32Array(rapidIdx.length * 3);
  rapidIdx.forEach((j, k) => { rp[3 * k] = xyz[3 * j]; rp[3 * k + 1] = xyz[3 * j + 1]; rp[3 * k + 2] = xyz[3 * j + 2]; });
  const rg = new THREE.BufferGeometry();
  rg.setAttribute("position", new THREE.BufferAttribute(rp, 3));
  const rl = new THREE.LineSegments(rg, new THREE.LineDashedMaterial({ color: 0xd62728, dashSize: 1.5, gapSize: 1.0 }));
  rl.computeLineDistances();
  scene.add(rl);
  pathGeom.computeBoundingBox();
  bounds.copy(pathGeom.boundingBox);
}
if (D.stock) bounds.expandByPoint(new THREE.Vector3(...D.stock[0])).expandByPoint(new THREE.Vector3(...D.stock[1]));
if (bounds.isEmpty() && D.cube) bounds.set(new THREE.Vector3(...D.cube[0]), new THREE.Vector3(...D.cube[1]));

// colour maps: a continuous ramp, and one colour per cause
const RAMP = [[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551], [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]];  // viridis
function ramp(u) {
  u = Math.min(1, Math.max(0, u)) * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(u)), f = u - i;
  return RAMP[i].map((c, k) => c + f * (RAMP[i + 1][k] - c));
}
const CAUSE_COLOURS = ["#2ca02c", "#1f77b4", "#17becf", "#9467bd", "#d62728", "#ff7f0e", "#8c564b",
  "#e377c2", "#bcbd22", "#7f7f7f", "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5"];
function causeColour(k) {
  if (k === D.causes.length - 1) return "#cccccc";            // at rest
  if (k === D.causes.length - 2) return "#bcbd22";            // transitions (ramps, blends)
  return CAUSE_COLOURS[k % CAUSE_COLOURS.length];
}
const legend = document.getElementById("legend");
let colourMode = null;
function colourBy(mode) {
  colourMode = mode;
  if (!P) return;
  const q = quantity[mode];
  let lo = 0, hi = 1, label = "";
  if (mode === "speed") { hi = 0; for (const v of q) hi = Math.max(hi, v); label = "mm/s"; }
  if (mode === "feed_ratio") { hi = 1; label = "of F"; }
  if (mode === "kappa" || mode === "psi_min") { lo = Infinity; hi = -Infinity; for (const v of q) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  if (!(hi > lo)) hi = lo + 1e-6;            // one value everywhere: no division by zero
  const c = new THREE.Color();
  for (let i = 0; i < P.n; i++) {
    let rgb;
    if (mode === "binding") { c.set(causeColour(q[i])); rgb = [c.r, c.g, c.b]; }
    else rgb = ramp((q[i] - lo) / (hi - lo));
    colours[3 * i] = rgb[0]; colours[3 * i + 1] = rgb[1]; colours[3 * i + 2] = rgb[2];
  }
  pathGeom.attributes.color.needsUpdate = true;
  if (mode === "binding") {
    const seen = new Set(q);
    legend.innerHTML = D.causes.map((n, k) => seen.has(k) ? `<span><i style="background:${causeColour(k)}"></i>${n}</span>` : "").join("");
  } else {
    const f = (v) => (mode === "feed_ratio" ? `${(100 * v).toFixed(0)} %` : v.toFixed(mode === "kappa" || mode === "psi_min" ? 3 : 1));
    legend.innerHTML = RAMP.map((r, k) => `<span><i style="background:rgb(${r.map((x) => Math.round(255 * x)).join(",")})"></i>` +
      `${f(lo + (hi - lo) * k / (RAMP.length - 1))}</span>`).join("") + ` ${label}; rapids dashed red`;
  }
  render();
}

// ---- findings: markers where their line starts
const SEV = { error: 0xd62728, warning: 0xff8c00, info: 0x1f77b4 };
const size = Math.max(bounds.getSize(new THREE.Vector3()).length(), 1);
for (const f of D.findings) {
  if (!f.at) continue;
  const m = new THREE.Mesh(new THREE.SphereGeometry(size * 0.008, 12, 8), new THREE.MeshBasicMaterial({ color: SEV[f.severity] || 0x000000 }));
  m.position.set(...f.at);
  scene.add(m);
}
const marker = new THREE.Mesh(new THREE.SphereGeometry(size * 0.01, 16, 12), new THREE.MeshBasicMaterial({ color: 0x00aa00 }));
scene.add(marker);
const highlight = new THREE.Points(new THREE.BufferGeometry(), new THREE.PointsMaterial({ color: 0xffcc00, size: 4, sizeAttenuation: false }));
scene.add(highlight);

function home() {
  const c = bounds.getCenter(new THREE.Vector3());
  controls.target.copy(c);
  camera.position.set(c.x + 0.9 * size, c.y - 1.3 * size, c.z + 0.9 * size);
  camera.near = size / 1000; camera.far = size * 100;
  camera.updateProjectionMatrix();
  controls.update();
  render();
}
function render() { renderer.render(scene, camera); }
controls.addEventListener("change", render);

// ---- the time slider: the tool at the stream's sample
const slider = document.getElementById("time-slider"), timeLabel = document.getElementById("time-label");
slider.max = String(Math.max(0, (P ? P.n : 1) - 1));
function setIndex(i) {
  if (!P) return;
  i = Math.max(0, Math.min(P.n - 1, i | 0));
  slider.value = String(i);
  marker.position.set(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
  timeLabel.textContent = `t = ${times[i].toFixed(3)} s, line ${lineOf[i]}`;
  render();
}
slider.addEventListener("input", () => setIndex(Number(slider.value)));

// ---- per-line times (report/view3d.time_accounting), looked up by line number
let idxOf = null, ltTime = null, ltLost = null, ltCause = null;
if (D.line_time && D.line_time.n) {
  const ln = typed(D.line_time.line, Int32Array);
  ltTime = typed(D.line_time.time_s, Float32Array);
  ltLost = typed(D.line_time.lost_vs_feed_s, Float32Array);
  ltCause = typed(D.line_time.cause, Int32Array);
  let top = 0;
  for (const v of ln) top = Math.max(top, v);
  idxOf = new Int32Array(top + 1).fill(-1);
  for (let i = 0; i < ln.length; i++) if (ln[i] >= 0) idxOf[ln[i]] = i;
}
function lineTime(n) {
  if (!idxOf || n < 0 || n >= idxOf.length || idxOf[n] < 0) return null;
  const i = idxOf[n];
  return [ltTime[i], ltLost[i], D.causes[ltCause[i]]];
}

// ---- the listing, virtualised: only the rows in view exist
const listing = document.getElementById("listing"), spacer = document.getElementById("listing-spacer");
const ROW = 16, lines = D.lines;
spacer.style.height = `${lines.length * ROW}px`;
let selected = null;
function esc(s) { return s.replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;"); }
function drawRows() {
  const a = Math.max(0, Math.floor(listing.scrollTop / ROW) - 20);
  const b = Math.min(lines.length, Math.ceil((listing.scrollTop + listing.clientHeight) / ROW) + 20);
  let h = "";
  for (let i = a; i < b; i++) {
    const n = i + 1, lt = lineTime(n);
    h += `<div class="gline${n === selected ? " sel" : ""}" data-line="${n}" style="top:${i * ROW}px">` +
      `<span class="n">${n}</span><span class="t">${lt ? lt[0].toFixed(3) + " s" : ""}</span>${esc(lines[i])}</div>`;
  }
  spacer.innerHTML = h;
}
listing.addEventListener("scroll", drawRows);
spacer.addEventListener("click", (e) => {
  const row = e.target.closest(".gline");
  if (row) selectLine(Number(row.dataset.line), false);
});
const info = document.getElementById("line-info");
function selectLine(n, centre) {
  selected = n;
  const top = (n - 1) * ROW;
  if (top < listing.scrollTop || top > listing.scrollTop + listing.clientHeight - ROW) listing.scrollTop = Math.max(0, top - listing.clientHeight / 3);
  drawRows();
  const pts = [];
  for (let i = 0; i < lineOf.length; i++) if (lineOf[i] === n) pts.push(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
  highlight.geometry.dispose();
  highlight.geometry = new THREE.BufferGeometry();
  highlight.geometry.setAttribute("position", new THREE.Float32BufferAttribute(pts, 3));
  const lt = lineTime(n);
  info.textContent = lt ? `line ${n}: ${lt[0].toFixed(3)} s in all, ${lt[1].toFixed(3)} s lost against F; binds most: ${lt[2]}`
    : `line ${n}: no motion`;
  if (centre && centre.length === 3) {
    const to = new THREE.Vector3(...centre), d = to.clone().sub(controls.target);
    controls.target.copy(to);
    camera.position.add(d);
    controls.update();
  }
  render();
}

// ---- the findings list
const fl = document.getElementById("findings-list");
fl.innerHTML = D.findings.length ? D.findings.map((f, k) =>
  `<div class="finding ${f.severity}" data-k="${k}">${f.severity}: ${f.code}${f.line != null ? " (line " + f.line + ")" : ""}: ${esc(f.message)}</div>`).join("")
  : "<div class='finding ok'>No findings.</div>";
fl.addEventListener("click", (e) => {
  const el = e.target.closest(".finding");
  if (!el || el.dataset.k === undefined) return;
  const f = D.findings[Number(el.dataset.k)];
  if (f.line != null) selectLine(f.line, f.at);
});

// what the view leaves out, stated
const notes = [];
if (P) notes.push(`path: ${P.n} setpoints, ${P.stride > 1 ? "one in " + P.stride + " of the stream's" : "every one of the stream"} (${(1000 * P.stride / P.rate_hz).toPrecision(3)} ms apart)`);
if (D.part) notes.push(`part: ${D.part.n_tri} triangles` + (D.part.simplified_mm > 0 ? `, simplified within ${D.part.simplified_mm.toPrecision(3)} mm` : ", as simulated"));
document.getElementById("view-note").textContent = notes.join("; ");

document.getElementById("colour-by").addEventListener("change", (e) => colourBy(e.target.value));
document.getElementById("reset-view").addEventListener("click", home);
home();
colourBy(document.getElementById("colour-by").value);
setIndex(0);
drawRows();
window.VIEW = {
  ready: true,
  samples: P ? P.n : 0,
  colourBy, setIndex, selectLine,
  colourMode: () => colourMode,
  colours: () => Array.from(colours ? colours.slice(0, Math.min(colours.length, 3000)) : []),
  marker: () => marker.position.toArray(),
  target: () => controls.target.toArray(),
  time: (i) => times[i],
  selected: () => selected,
};
