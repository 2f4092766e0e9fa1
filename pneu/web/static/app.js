// The pneu dashboard page: one WebSocket of pushes (status, decimated points, jobs, plans) and plain
// fetch() calls for every action. No build step: uPlot (global) and three.js (ES module) are vendored.
"use strict";

const $ = (id) => document.getElementById(id);
const S = { session: null, status: null, jobs: [], plans: [], ws: null, role: null,
            pts: null, window_s: 30, charts: {}, dirty: false, path: null, pathJob: null,
            view3d: null, follow: true, lastJobId: null };
const FINISHED = ["done", "aborted", "failed", "interrupted", "cancelled"];
const WAITING = ["validating", "preparing", "queued"];

// ------------------------------------------------------------------ helpers
function fmtS(s) {
  if (s === null || s === undefined) return "--:--";
  s = Math.round(s);
  const h = Math.floor(s / 3600), m = Math.floor(s / 60) % 60, r = s % 60;
  return (h ? h + ":" + String(m).padStart(2, "0") : m) + ":" + String(r).padStart(2, "0");
}
function esc(t) { return String(t ?? "").replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }
let msgTimer = null;
function say(text, isError) {
  const m = $("message");
  m.textContent = text; m.className = "message" + (isError ? " err" : ""); m.hidden = false;
  clearTimeout(msgTimer); msgTimer = setTimeout(() => { m.hidden = true; }, isError ? 8000 : 3000);
}
async function api(method, url, body) {
  const opt = { method, headers: {} };
  if (body instanceof FormData) opt.body = body;
  else if (body !== undefined) { opt.body = JSON.stringify(body); opt.headers["Content-Type"] = "application/json"; }
  const r = await fetch(url, opt);
  let doc = null;
  try { doc = await r.json(); } catch (e) { doc = { ok: false, error: { message: r.status + " " + r.statusText } }; }
  if (r.status === 401) { showLogin(); }
  if (!r.ok || doc.ok === false) {
    const err = new Error((doc.error && doc.error.message) || ("HTTP " + r.status));
    err.code = doc.error && doc.error.code; throw err;
  }
  return doc;
}
function confirmDialog(text) {
  return new Promise((resolve) => {
    const d = $("confirm");
    $("confirmtext").textContent = text;
    d.onclose = () => resolve(d.returnValue === "ok");
    d.returnValue = "cancel";
    d.showModal();
  });
}

// ------------------------------------------------------------------ login / session
function showLogin() { $("login").hidden = false; }
$("loginform").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  try {
    await api("POST", "/api/login", { token: $("token").value });
    $("login").hidden = true; start();
  } catch (e) { $("loginerror").textContent = e.message; }
});

async function start() {
  let s;
  try { s = await api("GET", "/api/session"); } catch (e) { return; }
  S.session = s; S.role = s.role; S.window_s = s.window_s;
  document.body.classList.toggle("observer", s.role !== "operator");
  $("role").textContent = s.role + (s.auth ? "" : " (local)");
  const sel = $("sample");
  if (sel.options.length === 1) for (const n of s.samples) { const o = document.createElement("option"); o.value = n; o.textContent = n; sel.appendChild(o); }
  S.pts = {}; for (const f of s.fields) S.pts[f] = [];
  makeCharts(); connect(); loadIdentification(); init3d();
}

// ------------------------------------------------------------------ WebSocket
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  S.ws = ws;
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "tick") onTick(m);
    else if (m.type === "jobs") { S.jobs = m.jobs; renderJobs(); }
    else if (m.type === "plans") { S.plans = m.plans; renderPlans(); }
  };
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "ok"; };
  ws.onclose = () => { $("conn").textContent = "offline"; $("conn").className = "bad"; setTimeout(connect, 1000); };
}

function onTick(m) {
  if (m.pneud === false) { $("conn").textContent = "pneud not answering"; $("conn").className = "bad"; }
  else if (S.ws && S.ws.readyState === 1) { $("conn").textContent = "live"; $("conn").className = "ok"; }
  if (m.status) {
    // homing sets the encoder zeros: values from before it are in another frame, drop them from the plots
    if (S.status && !S.status.homed && m.status.homed && S.pts) {
      for (const f in S.pts) S.pts[f].length = 0;
      S.tCut = m.status.loop.elapsed_s;  // loop time, as the points' t_s: later pushes may still hold older ones
    }
    S.status = m.status; renderStatus();
  }
  if (m.points) addPoints(m.points);
}

// ------------------------------------------------------------------ status
function renderStatus() {
  const st = S.status, j = st.job;
  const el = $("state");
  el.textContent = st.state; el.className = "state " + st.state; el.dataset.state = st.state;
  let cause = st.fault ? st.fault.message : "";
  if (!cause && st.state === "ESTOP") cause = "emergency stop: reset to clear";
  if (!cause && st.rt && st.rt.warnings.length) cause = st.rt.warnings[0];
  $("cause").textContent = cause;
  $("homed").textContent = st.homed ? "yes" : "no";
  $("override").textContent = st.override.toFixed(2);
  $("jobname").textContent = j ? `${j.id} ${j.name}` : "-";
  $("layer").textContent = j ? `${j.layer}/${j.layers}` : "-";
  $("eta").textContent = j ? fmtS(j.eta_s) : "-";
  const pct = j ? j.percent : 0;
  $("progress").textContent = pct.toFixed(1) + " %"; $("progress").dataset.percent = pct;
  $("progressbar").style.width = pct + "%";
  const L = st.loop, lat = L.lateness_us, comp = L.compute_us;
  $("loop").textContent = `${L.clock} ${L.period_s * 1e3} ms  ticks ${L.ticks}  late ${L.late_ticks}  missed ${L.missed_ticks}\n` +
    `lateness p50/p99/max ${lat.p50}/${lat.p99}/${lat.max} us   compute p99 ${comp.p99} us\n` +
    `pistons ${st.pistons_mm.map((v) => v.toFixed(2)).join(" ")} mm   valves ${st.valves_v.map((v) => v.toFixed(2)).join(" ")} V\n` +
    `telemetry drops ${st.telemetry.drops}   plot points ${S.session ? S.session.rate_hz : "-"} /s` +
    (st.rt.warnings.length ? "\n" + st.rt.warnings.join("\n") : "");
  const jid = j ? j.id : null;
  if (jid !== S.lastJobId) {
    S.lastJobId = jid;
    if (jid !== null) { if (S.view3d && S.view3d.trace) S.view3d.traceN = 0; loadJobPath(jid); }
  }
  if (S.path && S.pathJob !== null && j && j.id === S.pathJob) markDone(j.segment);
  drawPosition();
}

// ------------------------------------------------------------------ plots (uPlot)
const AX = ["#2563eb", "#16a34a", "#dc2626"];
function series(label, color, dash) { return { label, stroke: color, width: 1.4, dash: dash ? [5, 4] : undefined }; }
function makeCharts() {
  const defs = {
    pos: { el: "plot-pos", fields: ["ref_a", "y_a", "ref_b", "y_b", "ref_c", "y_c"],
           s: [series("ref A", AX[0], true), series("A", AX[0]), series("ref B", AX[1], true), series("B", AX[1]),
               series("ref C", AX[2], true), series("C", AX[2])] },
    err: { el: "plot-err", fields: ["ee_err_mm"], s: [series("|e| mm", "#7c3aed")] },
    p: { el: "plot-p", fields: ["p1_a", "p1_b", "p1_c", "p2_a", "p2_b", "p2_c"],
         s: [series("P1 A", AX[0]), series("P1 B", AX[1]), series("P1 C", AX[2]),
             series("P2 A", AX[0], true), series("P2 B", AX[1], true), series("P2 C", AX[2], true)] },
    u: { el: "plot-u", fields: ["u_a", "u_b", "u_c"], s: [series("u A", AX[0]), series("u B", AX[1]), series("u C", AX[2])] },
  };
  for (const [name, d] of Object.entries(defs)) {
    if (S.charts[name]) continue;
    const box = $(d.el);
    const opts = { width: Math.max(300, box.clientWidth), height: 150, cursor: { show: false }, legend: { show: true, live: false },
                   scales: { x: { time: false } }, series: [{ label: "t s" }, ...d.s],
                   axes: [{ size: 28 }, { size: 64 }] };
    const data = [[], ...d.fields.map(() => [])];
    S.charts[name] = { plot: new uPlot(opts, data, box), fields: d.fields, box };
  }
  window.addEventListener("resize", () => { for (const c of Object.values(S.charts)) c.plot.setSize({ width: Math.max(300, c.box.clientWidth), height: 150 }); });
  requestAnimationFrame(redraw);
}
function addPoints(cols) {
  const P = S.pts, keep = cols.t_s.map((t) => !(S.tCut > t));
  for (const f in cols) if (P[f]) cols[f].forEach((v, k) => { if (keep[k]) P[f].push(v); });
  if (!P.t_s.length) return;
  const t = P.t_s, tEnd = t[t.length - 1];
  let cut = 0;
  while (cut < t.length && t[cut] < tEnd - S.window_s) cut++;
  if (cut > 0) for (const f in P) P[f].splice(0, cut);
  S.dirty = true;
}
function redraw() {
  if (S.dirty) {
    S.dirty = false;
    for (const c of Object.values(S.charts)) c.plot.setData([S.pts.t_s, ...c.fields.map((f) => S.pts[f])]);
    drawPosition();
    draw2d();
  }
  requestAnimationFrame(redraw);
}

// ------------------------------------------------------------------ path view
async function loadJobPath(jobId) {
  try {
    const r = await api("GET", `/api/jobs/${jobId}/path`);
    if (r.path) setPath(r.path, jobId, `job ${jobId}: ${r.path.name}`);
    else $("pathinfo").textContent = `job ${jobId}: ${r.reason}`;
  } catch (e) { say(e.message, true); }
}
function setPath(path, jobId, label) {
  // flatten segments in job order: the loop counts segments over the whole job (status job.segment)
  let g = 0;
  for (const layer of path.layers) for (const s of layer.segments) s.g = g++;
  S.path = path; S.pathJob = jobId; S.doneSeg = -1;
  $("pathinfo").textContent = label + (path.thinned_by > 1 ? ` (every ${path.thinned_by}th point)` : "");
  const sel = $("layersel"); sel.innerHTML = "";
  const o = document.createElement("option"); o.value = "follow"; o.textContent = "follow the job"; sel.appendChild(o);
  path.layers.forEach((l, i) => { const e = document.createElement("option"); e.value = i; e.textContent = `${i + 1} (z ${l.z})`; sel.appendChild(e); });
  build3d(); draw2d();
}
$("layersel").addEventListener("change", () => draw2d());

function markDone(segment) {
  const done = segment - 1;  // 1-based segment being printed; the ones before it are printed
  if (done === S.doneSeg) return;
  S.doneSeg = done; colour3d(); draw2d();
}

function currentLayerIndex() {
  const v = $("layersel").value;
  if (v && v !== "follow") return +v;
  const j = S.status && S.status.job;
  if (j && S.pathJob === j.id) return Math.max(0, j.layer - 1);
  return 0;
}

function draw2d() {
  const c = $("view2d"), ctx = c.getContext("2d");
  ctx.clearRect(0, 0, c.width, c.height);
  if (!S.path) { ctx.fillStyle = "#6b7280"; ctx.fillText("no path: plan and preview a job, or start one here", 12, 20); return; }
  let x0 = 1e9, x1 = -1e9, y0 = 1e9, y1 = -1e9;
  for (const l of S.path.layers) for (const s of l.segments) for (const p of s.points) {
    x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]);
  }
  const pad = 16, sc = Math.min((c.width - 2 * pad) / Math.max(x1 - x0, 1), (c.height - 2 * pad) / Math.max(y1 - y0, 1));
  const X = (x) => pad + (x - x0) * sc, Y = (y) => c.height - pad - (y - y0) * sc;
  const li = currentLayerIndex(), layer = S.path.layers[li];
  if (!layer) return;
  for (const s of layer.segments) {
    ctx.beginPath();
    s.points.forEach((p, k) => (k ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    if (s.kind === "travel") { ctx.strokeStyle = "#d1d5db"; ctx.setLineDash([4, 3]); ctx.lineWidth = 1; }
    else { ctx.strokeStyle = s.g < S.doneSeg ? "#ea580c" : "#93c5fd"; ctx.setLineDash([]); ctx.lineWidth = 3; }
    ctx.stroke();
    if (s.kind === "print" && s.g === S.doneSeg && S.pts && S.pts.x_mm.length) {
      // the segment being printed: printed up to the path point nearest the nozzle
      const n = S.pts.x_mm.length - 1, x = S.pts.x_mm[n], y = S.pts.y_mm[n];
      let kBest = 0, dBest = 1e18;
      s.points.forEach((p, k) => { const d = (p[0] - x) ** 2 + (p[1] - y) ** 2; if (d < dBest) { dBest = d; kBest = k; } });
      ctx.beginPath(); ctx.strokeStyle = "#ea580c"; ctx.setLineDash([]); ctx.lineWidth = 3;
      s.points.slice(0, kBest + 1).forEach((p, k) => (k ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
      ctx.lineTo(X(x), Y(y)); ctx.stroke();
    }
  }
  ctx.setLineDash([]);
  // the measured trace of this layer while extruding: what is really deposited
  const P = S.pts; if (!P || !P.x_mm.length) return;
  ctx.fillStyle = "rgba(220,38,38,0.35)";
  for (let k = 0; k < P.x_mm.length; k++) if (P.extrude[k] > 0.5 && P.layer[k] === li) ctx.fillRect(X(P.x_mm[k]) - 1, Y(P.y_mm[k]) - 1, 2, 2);
  const n = P.x_mm.length - 1;
  ctx.fillStyle = "#dc2626"; ctx.beginPath(); ctx.arc(X(P.x_mm[n]), Y(P.y_mm[n]), 4, 0, 7); ctx.fill();
  ctx.fillStyle = "#6b7280"; ctx.fillText(`layer ${li + 1}/${S.path.layers.length}  z ${layer.z} mm`, 8, 12);
}

function webglOK() {
  try { const c = document.createElement("canvas"); return !!(c.getContext("webgl2") || c.getContext("webgl")); }
  catch (e) { return false; }
}
async function init3d() {
  const box = $("view3d");
  if (!webglOK()) { box.textContent = "3D view needs WebGL (per-layer view below)"; return; }
  const THREE = await import("three");
  const { OrbitControls } = await import("three/addons/controls/OrbitControls.js");
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setSize(box.clientWidth, box.clientHeight);
  box.textContent = ""; box.appendChild(renderer.domElement);
  const scene = new THREE.Scene(); scene.background = new THREE.Color(0x0f172a);
  const camera = new THREE.PerspectiveCamera(40, box.clientWidth / box.clientHeight, 1, 5000);
  camera.up.set(0, 0, 1);
  const controls = new OrbitControls(camera, renderer.domElement);
  const marker = new THREE.Mesh(new THREE.SphereGeometry(3, 12, 8), new THREE.MeshBasicMaterial({ color: 0xef4444 }));
  scene.add(marker);
  const grid = new THREE.GridHelper(300, 12, 0x334155, 0x1e293b); grid.rotation.x = Math.PI / 2; grid.position.z = -300; scene.add(grid);
  S.view3d = { THREE, renderer, scene, camera, controls, marker, grid, lines: null };
  camera.position.set(250, -350, -50); controls.target.set(0, 0, -290); controls.update();
  (function loop() { controls.update(); renderer.render(scene, camera); requestAnimationFrame(loop); })();
  if (S.path) build3d();
}
function build3d() {
  const V = S.view3d; if (!V || !S.path) return;
  const { THREE } = V;
  if (V.lines) { V.scene.remove(V.lines); V.lines.geometry.dispose(); }
  const pos = [], segOf = [], kinds = [], range = {};
  let lo = [1e9, 1e9, 1e9], hi = [-1e9, -1e9, -1e9];
  for (const l of S.path.layers) for (const s of l.segments) for (let k = 1; k < s.points.length; k++) {
    const a = s.points[k - 1], b = s.points[k];
    if (!(s.g in range)) range[s.g] = [segOf.length, segOf.length];
    range[s.g][1] = segOf.length + 2;
    pos.push(...a, ...b); segOf.push(s.g, s.g); kinds.push(s.kind, s.kind);
    for (let i = 0; i < 3; i++) { lo[i] = Math.min(lo[i], a[i], b[i]); hi[i] = Math.max(hi[i], a[i], b[i]); }
  }
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.Float32BufferAttribute(pos, 3));
  geo.setAttribute("color", new THREE.Float32BufferAttribute(new Float32Array(pos.length), 3));
  V.lines = new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ vertexColors: true }));
  V.segOf = segOf; V.kinds = kinds; V.range = range; V.pos = pos;
  V.scene.add(V.lines); colour3d();
  const c = lo.map((v, i) => (v + hi[i]) / 2), r = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 20);
  V.grid.position.z = lo[2];
  V.controls.target.set(c[0], c[1], c[2]); V.camera.position.set(c[0] + 1.2 * r, c[1] - 1.6 * r, c[2] + 1.0 * r); V.controls.update();
}
const RGB_TRAVEL = [0.28, 0.33, 0.41], RGB_DONE = [0.98, 0.45, 0.09], RGB_TODO = [0.23, 0.51, 0.96];
function colour3d() {
  const V = S.view3d; if (!V || !V.lines) return;
  const col = V.lines.geometry.getAttribute("color");
  for (let i = 0; i < V.segOf.length; i++) {
    const rgb = V.kinds[i] === "travel" ? RGB_TRAVEL : V.segOf[i] < S.doneSeg ? RGB_DONE : RGB_TODO;
    col.setXYZ(i, rgb[0], rgb[1], rgb[2]);
  }
  col.needsUpdate = true;
  V.partialAt = 0;
}
function colourCurrent3d() {
  // the segment being printed: printed up to the path vertex nearest the nozzle (as in the layer view)
  const V = S.view3d, P = S.pts; if (!V || !V.lines || !P || !P.x_mm.length) return;
  const r = V.range[S.doneSeg]; if (!r || V.kinds[r[0]] !== "print") return;
  const n = P.x_mm.length - 1, x = P.x_mm[n], y = P.y_mm[n], z = P.z_mm[n];
  let best = r[0], dBest = 1e18;
  for (let i = r[0]; i < r[1]; i++) {
    const d = (V.pos[3 * i] - x) ** 2 + (V.pos[3 * i + 1] - y) ** 2 + (V.pos[3 * i + 2] - z) ** 2;
    if (d < dBest) { dBest = d; best = i; }
  }
  const col = V.lines.geometry.getAttribute("color");
  for (let i = r[0]; i < r[1]; i++) { const rgb = i <= best ? RGB_DONE : RGB_TODO; col.setXYZ(i, rgb[0], rgb[1], rgb[2]); }
  col.needsUpdate = true;
}
const TRACE_MAX = 100000;
function drawPosition() {
  const V = S.view3d, P = S.pts;
  if (!V || !P || !P.x_mm.length) return;
  const n = P.x_mm.length - 1;
  if (Number.isFinite(P.x_mm[n])) V.marker.position.set(P.x_mm[n], P.y_mm[n], P.z_mm[n]);
  // what is deposited: the measured nozzle positions while extruding, appended as they arrive
  if (!V.trace) {
    const { THREE } = V, g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(3 * TRACE_MAX), 3));
    g.setDrawRange(0, 0);
    V.trace = new THREE.Points(g, new THREE.PointsMaterial({ color: 0xef4444, size: 2.5, sizeAttenuation: false }));
    V.traceN = 0; V.traceT = -1e9; V.scene.add(V.trace);
  }
  const a = V.trace.geometry.getAttribute("position");
  for (let k = 0; k <= n; k++) {
    if (P.t_s[k] <= V.traceT || P.extrude[k] < 0.5 || !Number.isFinite(P.x_mm[k])) continue;
    if (V.traceN >= TRACE_MAX) break;
    a.setXYZ(V.traceN++, P.x_mm[k], P.y_mm[k], P.z_mm[k]);
  }
  V.traceT = P.t_s[n];
  const now = performance.now();
  if (S.pathJob !== null && now - (V.partialAt || 0) > 250) { V.partialAt = now; colourCurrent3d(); }
  a.needsUpdate = true; V.trace.geometry.setDrawRange(0, V.traceN);
}

// ------------------------------------------------------------------ controls
for (const b of document.querySelectorAll("button[data-cmd]")) {
  b.addEventListener("click", async () => {
    if (b.dataset.confirm && !(await confirmDialog(b.dataset.confirm))) return;
    command(b.dataset.cmd);
  });
}
async function command(cmd, args) {
  try { const r = await api("POST", "/api/cmd/" + cmd, args); say(`${cmd}: ok (${r.result.state || ""})`); }
  catch (e) { say(e.message, true); }
}
$("estop").addEventListener("click", () => command("estop"));  // never behind a dialog
$("ovr").addEventListener("input", () => { $("ovrval").textContent = (+$("ovr").value).toFixed(2); });
$("ovrset").addEventListener("click", () => command("override", { factor: +$("ovr").value }));

// ------------------------------------------------------------------ planning and the queue
$("planform").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const fd = new FormData();
  const f = $("file").files[0];
  if (f) fd.append("file", f, f.name); else if ($("sample").value) fd.append("sample", $("sample").value);
  for (const [id, key] of [["cell", "cell_mm"], ["layerh", "layer_mm"], ["optimizer", "optimizer"]]) if ($(id).value) fd.append(key, $(id).value);
  try { const r = await api("POST", "/api/plans", fd); say(`planning ${r.plan.name}...`); S.plans = [...S.plans.filter((p) => p.id !== r.plan.id), r.plan]; renderPlans(); }
  catch (e) { say(e.message, true); }
});
function renderPlans() {
  const box = $("plans");
  box.innerHTML = S.plans.slice().reverse().slice(0, 6).map((p) => {
    const st = p.stats || {};
    const info = p.state === "failed" ? `<div class="err">${esc(p.error)}</div>` :
      p.state === "planning" ? `<div class="bar"><div style="width:${p.percent}%"></div></div>${esc(p.stage)} ${p.layers ? `layer ${p.layer}/${p.layers}` : ""} ${p.percent}%` :
      `${st.points_total ?? "?"} points, ${st.layers ?? "?"} layers, print ${(st.print_length_mm ?? 0).toFixed(0)} mm` + (p.job_ids.length ? `, job ${p.job_ids.join(", ")}` : "");
    const btn = p.state === "ready" || p.state === "submitted" ?
      `<button data-preview="${p.id}">Preview</button> <button class="go" data-submit="${p.id}">Print</button>` : "";
    return `<div class="plan" data-plan="${p.id}" data-state="${p.state}"><b>${esc(p.name)}</b> <span class="unit">${esc(p.source)} · ${p.state}</span><div>${info}</div>${btn}</div>`;
  }).join("");
  for (const b of box.querySelectorAll("[data-preview]")) b.onclick = () => preview(+b.dataset.preview);
  for (const b of box.querySelectorAll("[data-submit]")) b.onclick = () => submitPlan(+b.dataset.submit);
}
async function preview(id) {
  try { const r = await api("GET", `/api/plans/${id}/preview`); setPath(r.path, null, `preview: ${r.path.name}`); }
  catch (e) { say(e.message, true); }
}
async function submitPlan(id) {
  const p = S.plans.find((q) => q.id === id); const st = S.status || {};
  const home = st.homed ? "" : " The rig is not homed: it homes first (each axis to its end stops).";
  if (!(await confirmDialog(`Print ${p.name}: ${p.stats.points_total} points, ${p.stats.layers} layers? The rig starts moving once the job is prepared.${home}`))) return;
  try {
    const r = await api("POST", `/api/plans/${id}/submit`, {});
    say(`job ${r.result.job_id} accepted`);
    if (!st.homed && st.state !== "HOMING") await api("POST", "/api/cmd/home");
  } catch (e) { say(e.message, true); }
}
function renderJobs() {
  const waiting = S.jobs.filter((r) => WAITING.includes(r.state) || r.state === "running" || r.state === "paused");
  const qb = $("queue").querySelector("tbody");
  qb.innerHTML = waiting.length ? waiting.map((r) => {
    const w = WAITING.includes(r.state);
    return `<tr data-job="${r.id}"><td>${r.id}</td><td>${esc(r.name)}</td><td>${r.state}<br><span class="unit">${esc(r.message)}</span></td>
      <td class="operator-only">${w ? `<button data-up="${r.id}" title="start earlier">&#9650;</button><button data-down="${r.id}" title="start later">&#9660;</button> <button data-cancel="${r.id}">cancel</button>` : ""}</td></tr>`;
  }).join("") : `<tr><td class="unit">no job waiting</td></tr>`;
  const pos = (id) => waiting.filter((r) => WAITING.includes(r.state)).findIndex((r) => r.id === id) + 1;
  for (const b of qb.querySelectorAll("[data-up]")) b.onclick = () => jobAction(+b.dataset.up, "reorder", { position: Math.max(1, pos(+b.dataset.up) - 1) });
  for (const b of qb.querySelectorAll("[data-down]")) b.onclick = () => jobAction(+b.dataset.down, "reorder", { position: pos(+b.dataset.down) + 1 });
  for (const b of qb.querySelectorAll("[data-cancel]")) b.onclick = () => jobAction(+b.dataset.cancel, "cancel");
  const fin = S.jobs.filter((r) => FINISHED.includes(r.state)).reverse();
  const hb = $("history").querySelector("tbody");
  hb.innerHTML = fin.map((r) => {
    const s = r.summary || {}, fe = s.following_error_max_mm, m = s.plausibility_margins || {};
    const close = Object.keys(m).sort((a, b) => m[b] - m[a]).slice(0, 2).map((k) => `${k} ${m[k].toFixed(2)}`).join(", ");
    const resumable = ["interrupted", "failed", "aborted"].includes(r.state);
    return `<tr data-job="${r.id}"><td>${r.id}</td><td>${esc(r.name)}</td><td>${r.state}</td><td>${r.start_layer}..${r.layer}/${r.layers}</td>
      <td>${s.wall_s !== undefined ? s.wall_s.toFixed(1) : ""}</td><td>${fe ? Math.max(...fe).toFixed(3) : ""}</td><td>${esc(close)}</td>
      <td>${esc(r.message)}</td><td>${s.samples ? `<button data-fig="${r.id}">figures</button>` : ""}
      ${resumable ? `<button class="operator-only" data-resume="${r.id}">resume</button>` : ""}</td></tr>`;
  }).join("");
  for (const b of hb.querySelectorAll("[data-fig]")) b.onclick = () => figures(+b.dataset.fig);
  for (const b of hb.querySelectorAll("[data-resume]")) b.onclick = async () => {
    if (await confirmDialog(`Resume job ${b.dataset.resume} from its journalled layer? The rig moves once it is prepared.`)) jobAction(+b.dataset.resume, "resume");
  };
}
async function jobAction(id, action, body) {
  try { const r = await api("POST", `/api/jobs/${id}/${action}`, body || {}); say(`job ${id}: ${action} ok` + (r.result.job_id !== id ? ` (job ${r.result.job_id})` : "")); }
  catch (e) { say(e.message, true); }
}
async function figures(id) {
  $("figures").textContent = `drawing the figures of job ${id}...`;
  try { const r = await api("GET", `/api/jobs/${id}/figures`); $("figures").innerHTML = r.figures.map((u) => `<img src="${u}" alt="">`).join(""); }
  catch (e) { $("figures").textContent = e.message; }
}
async function loadIdentification() {
  try {
    const r = await api("GET", "/api/identification");
    if (!r.present) return;
    $("ident").hidden = false; $("identfile").textContent = r.file;
    $("identvalues").querySelector("tbody").innerHTML = r.values.map(([k, v]) => `<tr><td>${esc(k)}</td><td>${esc(JSON.stringify(v))}</td></tr>`).join("");
    $("identfigs").innerHTML = r.figures.map((u) => `<img src="${u}" alt="">`).join("");
  } catch (e) { say(e.message, true); }
}

window.__pneu = S;  // for the browser test and the console
start();
