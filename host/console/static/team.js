// Team page: one WebSocket (common.js), the latest snapshot drawn on a canvas every
// animation frame, the tables refreshed a few times a second.
"use strict";

const state = {
  snap: null, snapNew: false,
  view: null,          // sticky world bounds {x0, y0, x1, y1}
};

// measured in the page; read by the tests and the benchmark
const stats = window.consoleStats = {
  frames: 0, drawn: 0, snapshots: 0, fps: 0, robots: 0,
  latencyMs: [],       // per drawn snapshot: draw time - snapshot build time
  lastReply: null,
};

// ---- drawing ---------------------------------------------------------------

function bestPose(r) { return r.fused && !r.stale.fused ? r.fused : (r.odo || r.truth || r.fused); }

function updateView(robots) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const r of robots) for (const p of [r.odo, r.fused, r.truth]) {
    if (!p) continue;
    x0 = Math.min(x0, p[0] - r.r); x1 = Math.max(x1, p[0] + r.r);
    y0 = Math.min(y0, p[1] - r.r); y1 = Math.max(y1, p[1] + r.r);
  }
  if (!isFinite(x0)) return;
  const m = 0.8;
  const want = { x0: x0 - m, y0: y0 - m, x1: x1 + m, y1: y1 + m };
  const v = state.view;
  if (!v) { state.view = want; return; }
  // grow at once, shrink slowly: the picture does not jitter
  const k = 0.02;
  v.x0 = want.x0 < v.x0 ? want.x0 : v.x0 + k * (want.x0 - v.x0);
  v.y0 = want.y0 < v.y0 ? want.y0 : v.y0 + k * (want.y0 - v.y0);
  v.x1 = want.x1 > v.x1 ? want.x1 : v.x1 + k * (want.x1 - v.x1);
  v.y1 = want.y1 > v.y1 ? want.y1 : v.y1 + k * (want.y1 - v.y1);
}

const DEPTH_COLOURS = ["#90caf9", "#a5d6a7", "#fff59d", "#ffcc80", "#ef9a9a", "#ce93d8"];

function draw() {
  stats.frames++;
  const snap = state.snap;
  if (!snap || !state.snapNew) return;
  state.snapNew = false;
  const cv = $("map"), g = cv.getContext("2d");
  const robots = snap.robots;
  updateView(robots);
  g.clearRect(0, 0, cv.width, cv.height);
  const v = state.view;
  if (!v) return;
  const s = Math.min(cv.width / (v.x1 - v.x0), cv.height / (v.y1 - v.y0));
  const X = (x) => (x - v.x0) * s, Y = (y) => cv.height - (y - v.y0) * s;
  // 1 m grid
  g.strokeStyle = "#eceff1"; g.lineWidth = 1; g.beginPath();
  for (let x = Math.ceil(v.x0); x <= v.x1; x++) { g.moveTo(X(x), 0); g.lineTo(X(x), cv.height); }
  for (let y = Math.ceil(v.y0); y <= v.y1; y++) { g.moveTo(0, Y(y)); g.lineTo(cv.width, Y(y)); }
  g.stroke();
  // neighbourhood edges (each once)
  const byId = new Map(robots.map((r) => [r.id, r]));
  g.strokeStyle = "#9e9e9e"; g.beginPath();
  for (const r of robots) {
    const p = bestPose(r);
    if (!p || !r.nbrs) continue;
    for (const j of r.nbrs) {
      const q = byId.get(j);
      if (!q || (j < r.id && q.nbrs && q.nbrs.includes(r.id))) continue;
      const pq = bestPose(q);
      if (pq) { g.moveTo(X(p[0]), Y(p[1])); g.lineTo(X(pq[0]), Y(pq[1])); }
    }
  }
  g.stroke();
  for (const r of robots) drawRobot(g, r, X, Y, s);
  if (snap.stop_all.engaged) {
    g.fillStyle = "rgba(198,40,40,0.85)"; g.font = "bold 20px DejaVu Sans, sans-serif";
    g.fillText(snap.stop_all.done ? "STOP-ALL: EVERY ROBOT AT REST"
      : `STOP-ALL SENT: ${snap.stop_all.not_stopped.length} NOT AT REST`, 12, 28);
  }
  stats.drawn++;
  stats.robots = robots.length;
  stats.latencyMs.push(Date.now() - snap.utime / 1000);
  if (stats.latencyMs.length > 600) stats.latencyMs.splice(0, stats.latencyMs.length - 600);
}

function arrow(g, x, y, th, len, dashed, colour) {
  if (!isFinite(len) || Math.abs(len) < 1) return;
  const ex = x + len * Math.cos(th), ey = y - len * Math.sin(th);
  g.strokeStyle = colour; g.setLineDash(dashed ? [4, 3] : []); g.lineWidth = 2;
  g.beginPath(); g.moveTo(x, y); g.lineTo(ex, ey); g.stroke(); g.setLineDash([]); g.lineWidth = 1;
}

function drawRobot(g, r, X, Y, s) {
  const rad = Math.max(3, r.r * s);
  if (r.fused) {   // fused: dashed orange outline
    g.strokeStyle = "#ef6c00"; g.setLineDash([3, 3]);
    g.beginPath(); g.arc(X(r.fused[0]), Y(r.fused[1]), rad, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
  }
  const p = r.odo || r.truth;
  if (!p) { drawTruth(g, r, X, Y); return; }
  const x = X(p[0]), y = Y(p[1]);
  g.fillStyle = r.depth === undefined ? "#e0e0e0" : DEPTH_COLOURS[Math.min(r.depth, DEPTH_COLOURS.length - 1)];
  g.globalAlpha = r.stale.state ? 0.35 : 1.0;
  g.beginPath(); g.arc(x, y, rad, 0, 2 * Math.PI); g.fill();
  g.strokeStyle = r.odo ? "#1565c0" : "#2e7d32"; g.stroke();
  g.beginPath(); g.moveTo(x, y); g.lineTo(x + rad * Math.cos(p[2]), y - rad * Math.sin(p[2])); g.stroke();
  g.globalAlpha = 1.0;
  const scale = 2.5 * s;      // arrow length: 2.5 s of travel
  arrow(g, x, y, p[2], (r.v || 0) * scale, false, "#37474f");
  const c = r.cmd;
  if (c && c.mode === "velocity") arrow(g, x, y, p[2], c.v * scale, true, "#c62828");
  else if (c && c.mode === "wheel") arrow(g, x, y, p[2], 0.5 * (c.left + c.right) * scale, true, "#c62828");
  g.fillStyle = "#000"; g.font = "11px DejaVu Sans, sans-serif";
  g.fillText(String(r.id) + (r.depth !== undefined ? ":" + r.depth : ""), x + rad + 2, y - 2);
  drawTruth(g, r, X, Y);
}

function drawTruth(g, r, X, Y) {   // ground truth on top
  if (r.truth) markTruth(g, X(r.truth[0]), Y(r.truth[1]));
}

// ---- tables -------------------------------------------------------------------

const fmt = (v, d = 2) => (v === null || v === undefined) ? "-" : Number(v).toFixed(d);
const fmtPose = (p) => p ? `${fmt(p[0])}, ${fmt(p[1])}, ${fmt(p[2] * 180 / Math.PI, 0)}` : "-";

function cmdText(c) {
  if (!c) return "-";
  switch (c.mode) {
    case "velocity": return `vel ${fmt(c.v)} m/s`;
    case "accel": return `acc ${fmt(c.a)} m/s² ≤${fmt(c.vmax)}`;
    case "wheel": return `wheel ${fmt(c.left)}/${fmt(c.right)}`;
    default: return c.mode;
  }
}

function setCell(td, text, cls) {
  if (td.textContent !== text) td.textContent = text;
  const c = cls || "";
  if (td.className !== c) td.className = c;
}

function renderTables() {
  const snap = state.snap;
  if (!snap) return;
  const tbody = $("robots").tBodies[0];
  const rows = new Map([...tbody.rows].map((tr) => [tr.dataset.robot, tr]));
  for (const r of snap.robots) {
    let tr = rows.get(String(r.id));
    if (!tr) {
      tr = tbody.insertRow();
      tr.dataset.robot = String(r.id);
      for (let i = 0; i < 12; i++) tr.insertCell();
    }
    rows.delete(String(r.id));
    const err = r.odo && r.truth ? Math.hypot(r.odo[0] - r.truth[0], r.odo[1] - r.truth[1]) : null;
    const stale = {};                   // ages as of now: they grow while nothing arrives
    for (const k of ["state", "fused", "truth", "cmd", "link"]) stale[k] = isStale(liveAge(r.age[k]));
    const rej = (snap.rejecting || {})[String(r.id)];
    let link = r.links ? Object.entries(r.links).map(([k, l]) => `${k} ${l.state}`).join(" ") : "-";
    if (rej) link += " | rejects this console's commands";
    const linkBad = rej || (r.links && Object.values(r.links).some((l) => l.state !== "up"));
    const age = liveAge(r.age.state !== undefined ? r.age.state : null);
    const cells = [
      [String(r.id)], [r.model || "-"],
      [fmtPose(r.odo), stale.state ? "stale" : ""], [fmtPose(r.fused), stale.fused ? "stale" : ""],
      [fmtPose(r.truth), stale.truth ? "stale" : ""], [fmt(err, 3)],
      [fmt(r.v), stale.state ? "stale" : ""], [fmt(r.v_truth), stale.truth ? "stale" : ""],
      [cmdText(r.cmd), stale.cmd ? "stale" : ""],
      [r.depth === undefined ? "-" : `${r.depth}${r.released ? "" : " held"}`],
      [link, linkBad ? "bad" : (stale.link ? "stale" : "")],
      [age === null ? "never" : fmt(age, 1), stale.state ? "stale" : ""],
    ];
    if (rej) tr.cells[10].title = rej.join("\n");
    cells.forEach(([t, c], i) => setCell(tr.cells[i], t, c));
  }
  for (const tr of rows.values()) tr.remove();
  $("robot-count").textContent = String(snap.robots.length);
  const pb = $("processes").tBodies[0];
  while (pb.rows.length > snap.processes.length) pb.deleteRow(-1);
  snap.processes.forEach((p, i) => {
    const tr = pb.rows[i] || pb.insertRow();
    while (tr.cells.length < 6) tr.insertCell();
    tr.dataset.process = p.name;
    [p.host, p.name, p.state, String(p.pid), String(p.restarts), fmt(p.uptime, 0)]
      .forEach((t, k) => setCell(tr.cells[k], t, k === 2 && p.state !== "running" ? "bad" : (p.stale ? "stale" : "")));
  });
  renderControl(snap);
  showEvents(snap);
}

// Stop-all as the robots report it: "STOPPED" only when every robot's own state is at
// rest; otherwise the robots that are not, and why.
function renderControl(snap) {
  const mine = showControl(snap.control.team, "you control the team", true, snap.pages || [], "team");
  const st = $("stop-status"), sa = snap.stop_all, detail = $("stop-detail");
  let text = "running", cls = "pill", lines = [];
  if (!session.connected) { text = "stop-all state unknown (disconnected)"; cls = "pill down"; }
  else if (sa.engaged && sa.done) { text = `STOPPED (${sa.by})`; cls = "pill engaged"; }
  else if (sa.engaged) {
    const n = sa.not_stopped.length, total = n + sa.at_rest.length;
    text = `STOP SENT, ${n} of ${total} not at rest (${sa.by})`; cls = "pill engaged warn";
    lines = sa.not_stopped.map((r) => `R${r.id}: ${r.why}`);
  }
  st.textContent = text; st.className = cls;
  const want = lines.join("\n");
  if (detail.textContent !== want) detail.textContent = want;
  detail.style.whiteSpace = "pre-line";
  $("resume-all").disabled = !(mine && sa.engaged);
}

// ---- wiring ---------------------------------------------------------------------

$("stop-all").onclick = () => send({ type: "stop_all" });
$("resume-all").onclick = () => send({ type: "resume_all" });
$("take-control").onclick = () => send({ type: "take", resource: "team" });
$("release-control").onclick = () => send({ type: "release", resource: "team" });

let fpsFrames = 0, fpsT0 = performance.now();
function frame(t) {
  draw();
  fpsFrames++;
  if (t - fpsT0 >= 1000) {
    stats.fps = fpsFrames * 1000 / (t - fpsT0); fpsFrames = 0; fpsT0 = t;
    $("fps").textContent = `${stats.fps.toFixed(0)} fps`;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
setInterval(renderTables, 250);
connect({
  stats,
  onMessage(m) { if (m.type === "snapshot") { state.snap = m; state.snapNew = true; stats.snapshots++; } },
});
