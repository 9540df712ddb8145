// Team page: one WebSocket (common.js), the latest snapshot drawn on a canvas every
// animation frame, the tables refreshed a few times a second.
"use strict";

const state = {
  snap: null, snapNew: false,
};

// measured in the page; read by the tests and the benchmark
const stats = window.consoleStats = {
  frames: 0, drawn: 0, snapshots: 0, fps: 0, robots: 0,
  tables: 0,           // renderings of the tables and the stop status (4 Hz)
  latencyMs: [],       // per drawn snapshot: draw time - snapshot build time
  lastReply: null,
};

// ---- drawing (teammap.js, plots.js) -----------------------------------------------

function draw() {
  stats.frames++;
  const snap = state.snap;
  if (!snap || !state.snapNew) return;
  state.snapNew = false;
  if (!TeamMap.draw($("map"), snap)) return;
  stats.drawn++;
  stats.robots = snap.robots.length;
  stats.latencyMs.push(Date.now() - snap.utime / 1000);
  if (stats.latencyMs.length > 600) stats.latencyMs.splice(0, stats.latencyMs.length - 600);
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
    case "estop": return `E-STOP${c.sender ? " (" + c.sender + ")" : ""}`;
    case "stop": return `STOP${c.sender ? " (" + c.sender + ")" : ""}`;
    default: return c.mode;
  }
}

function setCell(td, text, cls) {
  setText(td, text);
  setClass(td, cls || "");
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
  setText($("robot-count"), String(snap.robots.length));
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
  stats.tables++;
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
  setText(st, text); setClass(st, cls);
  setText(detail, lines.join("\n"));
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
    setText($("fps"), `${stats.fps.toFixed(0)} fps`);
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
setInterval(renderTables, 250);
TeamMap.attach($("map"), () => { state.snapNew = true; });
TeamMap.legend($("depth-key"));
$("map-fit").onclick = () => { TeamMap.fit(); state.snapNew = true; };
setInterval(Plots.draw, 500);
connect({
  stats,
  onMessage(m) {
    if (m.type === "snapshot") { state.snap = m; state.snapNew = true; stats.snapshots++; Plots.add(m); }
  },
});
