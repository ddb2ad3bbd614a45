// The hddp motion viewer: the robot drawn from its kinematics (segments between joint origins
// and link frames, computed by the binary at every step), the targets coloured by priority
// (the paper's Fig. 1: yellow, red, green), the task frames' traces, a time slider, and beside
// it the task costs per iteration and the joint torques and velocities against their limits.
//
// Test hook: `window.hddpViewer.setTime(seconds)` (also from the URL: `#t=0.1`, `#t=end`)
// shows one instant and renders it; `<html data-viewer="ready" data-step="i">` says what is
// shown. The data's layout is documented in src/bin/hddp/view/motion.rs.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const data = JSON.parse(document.getElementById('hddp-data').textContent);
const steps = data.positions.length; // N + 1 states
const duration = (steps - 1) * data.dt;
const PRIORITY = ['#e6b400', '#d62728', '#2ca02c', '#1f77b4', '#9467bd', '#8c564b'];
const OTHER = '#7f7f7f';
const rankColor = (priority) => PRIORITY[(priority - 1) % PRIORITY.length];
const taskColor = (task) => (task.reach ? rankColor(task.priority) : OTHER);
const jointColor = (j) => `hsl(${Math.round((360 * j) / data.joints.length)}, 65%, 45%)`;
const point = (i, p) => new THREE.Vector3(data.positions[i][3 * p], data.positions[i][3 * p + 1], data.positions[i][3 * p + 2]);

// ---- 3D scene -------------------------------------------------------------------------------
const view = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
view.append(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color('#f4f5f7');
scene.add(new THREE.HemisphereLight('#ffffff', '#8890a0', 2.2));
const sun = new THREE.DirectionalLight('#ffffff', 1.6);
sun.position.set(2, -3, 4);
scene.add(sun);

// Bounds of everything drawn, over the whole motion, to frame the camera and the floor.
const bounds = new THREE.Box3();
for (let i = 0; i < steps; i++) for (let p = 0; p < data.points.length; p++) bounds.expandByPoint(point(i, p));
for (const r of data.reaches) bounds.expandByPoint(new THREE.Vector3(...r.target));
const center = bounds.getCenter(new THREE.Vector3());
const size = Math.max(bounds.getSize(new THREE.Vector3()).length(), 0.3);

const grid = new THREE.GridHelper(2 * size, 20, '#b8bcc6', '#d8dbe2');
grid.rotation.x = Math.PI / 2; // the model is z-up; GridHelper lies in y = 0
grid.position.set(center.x, center.y, bounds.min.z);
scene.add(grid);

const camera = new THREE.PerspectiveCamera(35, 1, size / 100, size * 20);
camera.up.set(0, 0, 1);
camera.position.copy(center).add(new THREE.Vector3(1.5, -1.1, 0.7).multiplyScalar(size));
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.copy(center);
controls.update();

const material = (color, opacity = 1) =>
  new THREE.MeshStandardMaterial({ color, roughness: 0.6, transparent: opacity < 1, opacity });
const linkRadius = 0.012;
const sphere = new THREE.SphereGeometry(1, 24, 16);
const cylinder = new THREE.CylinderGeometry(1, 1, 1, 16); // along y, centred
const links = [];
const markers = [];
const linkMaterial = material('#4a5a78');
const jointMaterial = material('#2b3445');
data.points.forEach((pt, p) => {
  if (pt.parent !== null) {
    const link = new THREE.Mesh(cylinder, linkMaterial);
    link.scale.set(linkRadius, 1, linkRadius);
    scene.add(link);
    links.push({ mesh: link, from: pt.parent, to: p });
  }
  if (pt.kind === 'joint') {
    const joint = new THREE.Mesh(sphere, jointMaterial);
    joint.scale.setScalar(1.6 * linkRadius);
    scene.add(joint);
    markers.push({ mesh: joint, at: p });
  }
});
for (const reach of data.reaches) {
  const color = rankColor(reach.priority);
  const target = new THREE.Mesh(sphere, material(color, 0.45));
  target.scale.setScalar(0.03);
  target.position.set(...reach.target);
  scene.add(target);
  const frame = new THREE.Mesh(sphere, material(color));
  frame.scale.setScalar(0.018);
  scene.add(frame);
  markers.push({ mesh: frame, at: reach.point });
  const trace = Array.from({ length: steps }, (_, i) => point(i, reach.point));
  scene.add(new THREE.Line(new THREE.BufferGeometry().setFromPoints(trace), new THREE.LineBasicMaterial({ color })));
}

const yAxis = new THREE.Vector3(0, 1, 0);
function pose(step) {
  for (const { mesh, from, to } of links) {
    const a = point(step, from);
    const d = point(step, to).sub(a);
    const length = d.length();
    mesh.visible = length > 1e-6;
    if (!mesh.visible) continue;
    mesh.position.copy(a).addScaledVector(d, 0.5);
    mesh.quaternion.setFromUnitVectors(yAxis, d.divideScalar(length));
    mesh.scale.y = length;
  }
  for (const { mesh, at } of markers) mesh.position.copy(point(step, at));
}

function render() {
  renderer.render(scene, camera);
}
controls.addEventListener('change', render);
new ResizeObserver(() => {
  const { clientWidth: w, clientHeight: h } = view;
  renderer.setSize(w, h);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  render();
}).observe(view);

// ---- plots (2D canvas) ------------------------------------------------------------------------
// series: [{ color, points: [[x, y], ...] }]; limits: [y, ...] drawn dashed; cursor: an x drawn as a rule.
function plot(canvas, { series, log = false, xLabel, limits = [], cursor = null }) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  canvas.width = w * dpr;
  canvas.height = h * dpr;
  const g = canvas.getContext('2d');
  g.scale(dpr, dpr);
  g.font = '11px system-ui, sans-serif';
  const f = (y) => (log ? Math.log10(Math.max(y, 1e-300)) : y);
  let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const s of series) for (const [x, y] of s.points) {
    if (!Number.isFinite(f(y))) continue;
    x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, f(y)); y1 = Math.max(y1, f(y));
  }
  for (const y of limits) { y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  if (!(x1 > x0)) x1 = x0 + 1;
  if (!(y1 > y0)) { y0 -= 1; y1 += 1; }
  const pad = { l: 46, r: 10, t: 6, b: 26 };
  const X = (x) => pad.l + ((x - x0) / (x1 - x0)) * (w - pad.l - pad.r);
  const Y = (y) => h - pad.b - ((y - y0) / (y1 - y0)) * (h - pad.t - pad.b);
  g.strokeStyle = '#999';
  g.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
  g.fillStyle = '#444';
  g.textAlign = 'right';
  const ticks = log ? [y0, (y0 + y1) / 2, y1] : [y0, ...(y0 < 0 && y1 > 0 ? [0] : []), y1];
  for (const y of ticks) g.fillText(log ? `1e${Math.round(y)}` : `${Number(y.toPrecision(3))}`, pad.l - 4, Y(y) + 4);
  g.textAlign = 'left';
  g.fillText(`${Number(x0.toPrecision(3))}`, X(x0), h - 12);
  g.textAlign = 'right';
  g.fillText(`${Number(x1.toPrecision(3))}`, X(x1), h - 12);
  g.textAlign = 'center';
  g.fillText(xLabel, (X(x0) + X(x1)) / 2, h - 2);
  g.setLineDash([4, 3]);
  g.strokeStyle = '#c00';
  for (const y of limits) { g.beginPath(); g.moveTo(X(x0), Y(y)); g.lineTo(X(x1), Y(y)); g.stroke(); }
  g.setLineDash([]);
  for (const s of series) {
    g.strokeStyle = s.color;
    g.lineWidth = 1.3;
    g.beginPath();
    s.points.forEach(([x, y], k) => (k ? g.lineTo(X(x), Y(f(y))) : g.moveTo(X(x), Y(f(y)))));
    g.stroke();
  }
  if (cursor !== null) {
    g.strokeStyle = '#000';
    g.beginPath(); g.moveTo(X(cursor), pad.t); g.lineTo(X(cursor), h - pad.b); g.stroke();
  }
}

const symmetric = (values) => [...new Set(values.filter((v) => v !== null).flatMap((v) => [v, -v]))];
function drawPlots(step) {
  plot(document.getElementById('plot-costs'), {
    log: true,
    xLabel: 'iteration',
    series: data.tasks.map((task, k) => ({
      color: taskColor(task),
      points: data.history.map((costs, i) => [i + 1, costs[k]]),
    })),
  });
  const overTime = (rows) => data.joints.map((_, j) => ({
    color: jointColor(j),
    points: rows.map((row, i) => [i * data.dt, row[j]]),
  }));
  plot(document.getElementById('plot-torques'), {
    xLabel: 'time (s)', series: overTime(data.torques), limits: symmetric(data.limits.effort), cursor: step * data.dt,
  });
  plot(document.getElementById('plot-velocities'), {
    xLabel: 'time (s)', series: overTime(data.velocities), limits: symmetric(data.limits.velocity), cursor: step * data.dt,
  });
}

document.getElementById('summary').textContent =
  `${data.robot}, ${data.solver} ${data.status} after ${data.iterations} iterations; N = ${steps - 1}, dt = ${data.dt} s`;
document.getElementById('legend').innerHTML = data.tasks.map((t) =>
  `<div><span class="swatch" style="background:${taskColor(t)}"></span>task ${t.priority}: ${escape(t.name)}, final cost ${t.cost.toExponential(3)}</div>`).join('');
document.getElementById('joints').innerHTML = data.joints.map((name, j) =>
  `<span style="color:${jointColor(j)}">${escape(name)}</span>`).join(' ');
function escape(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' })[c]);
}

// ---- time ---------------------------------------------------------------------------------------
const slider = document.getElementById('time');
const clock = document.getElementById('clock');
const playButton = document.getElementById('play');
const speed = document.getElementById('speed');
slider.max = String(steps - 1);
let step = 0;
let playing = null; // { start: ms, from: s } while playing

function show(i) {
  step = Math.min(Math.max(Math.round(i), 0), steps - 1);
  slider.value = String(step);
  clock.textContent = `t = ${(step * data.dt).toFixed(3)} s of ${duration.toFixed(3)} s (step ${step})`;
  pose(step);
  drawPlots(step);
  render();
  document.documentElement.dataset.step = String(step);
}
function pause() {
  playing = null;
  playButton.textContent = 'Play';
}
function play() {
  playing = { start: performance.now(), from: step === steps - 1 ? 0 : step * data.dt };
  playButton.textContent = 'Pause';
  requestAnimationFrame(tick);
}
function tick(now) {
  if (!playing) return;
  const t = (playing.from + ((now - playing.start) / 1000) * Number(speed.value)) % (duration || 1);
  show(t / data.dt);
  requestAnimationFrame(tick);
}
playButton.addEventListener('click', () => (playing ? pause() : play()));
slider.addEventListener('input', () => { pause(); show(Number(slider.value)); });
speed.addEventListener('change', () => playing && play());

window.hddpViewer = {
  steps,
  duration,
  /** Shows the instant `seconds` (clamped to the motion, rounded to a step) and stops playback. */
  setTime(seconds) { pause(); show(seconds / data.dt); return step; },
  play,
  pause,
};
const fromHash = /(?:^#|&)t=([^&]+)/.exec(window.location.hash);
if (fromHash) window.hddpViewer.setTime(fromHash[1] === 'end' ? duration : Number(fromHash[1]));
else show(0);
document.documentElement.dataset.viewer = 'ready';
