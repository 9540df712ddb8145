// Scanner page: the RMMT cart of one robot. The thesis's keys (f, b, l, r, arrows)
// and buttons send the acquisition daemon's commands through the console; the
// localisation window draws the layout, the cart and every tile scanned, coloured by
// the chosen level's temperature; a gamepad (Gamepad API) maps to the same commands.
"use strict";

const st = {
  snap: null, robot: null, layout: null,
  samples: {},          // robot -> [sample], in order
  dirty: true, lastVideo: null, videoOpened: 0,
};
const fmtAge = (a) => a === null ? "never" : `${a.toFixed(1)} s`;
const stats = window.scannerStats = {
  snapshots: 0, samples: 0, sent: [], lastReply: null, draws: 0, keys: 0, gamepad: null,
};
const LEVELS = ["0.5", "1.5", "2.5", "3.5", "4.5", "5.5", "6.5", "7.5"];

function command(cmd) {
  if (st.robot === null) { addEvent("no scanner robot", true); return; }
  const msg = { type: "rmmt", robot: st.robot, cmd };
  if (cmd === "start") msg.argument = $("scan-name").value.trim();
  if (send(msg)) stats.sent.push(cmd);
}

// ---- layout -------------------------------------------------------------------------

async function loadLayout() {
  try {
    const r = await fetch("/api/layout");
    if (r.ok) { st.layout = await r.json(); st.dirty = true; }
  } catch (e) { /* no layout: tiles from the samples only */ }
}

const KIND = { ".": "floor", "@": "floor", ":": "perf", "C": "crac", "X": "column", "#": "wall",
               "^": "rack", "v": "rack", ">": "rack", "<": "rack" };
const FACE = { "^": [0, 1], "v": [0, -1], ">": [1, 0], "<": [-1, 0] };

function jet(t) {           // 0..1 -> rgb, the maps' colour scale
  const c = (x) => Math.max(0, Math.min(1, x));
  const r = c(1.5 - Math.abs(4 * t - 3)), g = c(1.5 - Math.abs(4 * t - 2)), b = c(1.5 - Math.abs(4 * t - 1));
  return `rgb(${Math.round(255 * r)},${Math.round(255 * g)},${Math.round(255 * b)})`;
}

function geometry(cv) {
  const L = st.layout;
  let nx = L ? L.nx : 10, ny = L ? L.ny : 10;
  const list = st.samples[st.robot] || [];
  for (const s of list) { nx = Math.max(nx, s.tile[0] + 1); ny = Math.max(ny, s.tile[1] + 1); }
  const tp = Math.floor(Math.min(cv.width / nx, cv.height / ny));
  return { nx, ny, tp, tile_m: L ? L.tile_m : 0.6096,
           X: (x) => x * tp, Y: (y) => (ny - y) * tp };   // tile coords -> px (y up)
}

function draw() {
  const cv = $("floor"), g = cv.getContext("2d");
  g.clearRect(0, 0, cv.width, cv.height);
  const G = geometry(cv), tp = G.tp, L = st.layout;
  if (L) {
    for (let i = 0; i < L.ny; i++) {
      const row = L.rows[i], y = L.ny - 1 - i;
      for (let x = 0; x < L.nx; x++) {
        const ch = row[x], kind = KIND[ch];
        const px = G.X(x), py = G.Y(y + 1);
        g.fillStyle = { floor: "#fafafa", perf: "#e3f2fd", crac: "#5d4037", column: "#212121",
                        wall: "#455a64", rack: "#9e9e9e" }[kind];
        g.fillRect(px, py, tp, tp);
        g.strokeStyle = "#cfd8dc"; g.lineWidth = 0.5; g.strokeRect(px, py, tp, tp);
        if (kind === "crac" || kind === "column") {     // not a temperature: a letter
          g.fillStyle = "#fff"; g.font = `${Math.round(tp * 0.45)}px DejaVu Sans, sans-serif`;
          g.textAlign = "center"; g.textBaseline = "middle";
          g.fillText(kind === "crac" ? "C" : "X", px + tp / 2, py + tp / 2);
        }
        if (kind === "rack") {                  // the front (inlet) face in blue
          const [fx, fy] = FACE[ch];
          g.strokeStyle = "#1565c0"; g.lineWidth = 2.5; g.beginPath();
          if (fx !== 0) { const ex = px + (fx > 0 ? tp : 0); g.moveTo(ex, py); g.lineTo(ex, py + tp); }
          else { const ey = py + (fy > 0 ? 0 : tp); g.moveTo(px, ey); g.lineTo(px + tp, ey); }
          g.stroke();
        } else if (kind === "perf") {
          g.fillStyle = "#90caf9";
          for (const [a, b] of [[0.3, 0.3], [0.7, 0.3], [0.3, 0.7], [0.7, 0.7]])
            g.fillRect(px + a * tp - 1, py + b * tp - 1, 2, 2);
        }
      }
    }
  }
  // scanned tiles, coloured by the chosen level
  const level = Number($("level").value || 0);
  const list = st.samples[st.robot] || [];
  const last = new Map();
  for (const s of list) last.set(s.tile.join(","), s);           // the current value of each tile
  let lo = Infinity, hi = -Infinity;
  for (const s of last.values()) { const v = s.levels[level]; if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
  if (hi - lo < 1) { lo = Math.floor(lo); hi = lo + 1; }
  for (const s of last.values()) {
    const v = s.levels[level], px = G.X(s.tile[0]), py = G.Y(s.tile[1] + 1);
    g.fillStyle = v === null ? "#bdbdbd" : jet((v - lo) / (hi - lo));
    g.fillRect(px + 1, py + 1, tp - 2, tp - 2);
  }
  drawScale(lo, hi, isFinite(lo));
  const c = cartOf(st.snap);
  if (c && c.status) drawCart(g, G, c);
  stats.draws++;
}

function drawScale(lo, hi, ok) {
  const cv = $("scale"), g = cv.getContext("2d");
  for (let i = 0; i < cv.width; i++) { g.fillStyle = jet(i / (cv.width - 1)); g.fillRect(i, 0, 1, cv.height); }
  $("scale-text").textContent = ok ? `${lo.toFixed(1)} .. ${hi.toFixed(1)} °C` : "no samples yet";
}

function drawCart(g, G, c) {
  const s = c.status, tp = G.tp;
  // registered tile
  g.strokeStyle = "#ef6c00"; g.lineWidth = 3;
  g.strokeRect(G.X(s.tile[0]) + 1.5, G.Y(s.tile[1] + 1) + 1.5, tp - 3, tp - 3);
  // obstacles
  const obs = [];
  if (s.blocked) obs.push(s.blocked);
  if (c.autoscan) obs.push(...c.autoscan.obstacles);
  g.strokeStyle = "#c62828"; g.lineWidth = 3;
  for (const [x, y] of obs) {
    const px = G.X(x), py = G.Y(y + 1);
    g.beginPath(); g.moveTo(px + 4, py + 4); g.lineTo(px + tp - 4, py + tp - 4);
    g.moveTo(px + tp - 4, py + 4); g.lineTo(px + 4, py + tp - 4); g.stroke();
  }
  // the cart at its measured floor pose, with its heading
  if (s.pose_known && s.cart[0] !== null) {
    const x = G.X(s.cart[0] / G.tile_m), y = G.Y(s.cart[1] / G.tile_m), th = s.cart[2];
    g.save(); g.translate(x, y); g.rotate(-th);
    g.fillStyle = "rgba(21,101,192,0.85)"; g.fillRect(-0.3 * tp, -0.3 * tp, 0.6 * tp, 0.6 * tp);
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath(); g.moveTo(0, 0); g.lineTo(0.45 * tp, 0); g.stroke();
    g.restore();
  }
  if (c.truth)                        // the robot's ground truth (simulation)
    markTruth(g, G.X(c.truth[0] / G.tile_m), G.Y(c.truth[1] / G.tile_m));
}

// ---- status, control ------------------------------------------------------------------

function cartOf(snap) { return snap && st.robot !== null ? snap.scanner[String(st.robot)] : null; }

function renderStatus() {
  const snap = st.snap;
  if (!snap) return;
  const sel = $("robot"), ids = Object.keys(snap.scanner);
  if (sel.options.length !== ids.length) {
    sel.innerHTML = "";
    for (const id of ids) { const o = document.createElement("option"); o.value = id; o.textContent = "R" + id; sel.appendChild(o); }
  }
  if (st.robot === null && ids.length) { st.robot = Number(ids[0]); sel.value = ids[0]; st.dirty = true; }
  const c = cartOf(snap), s = c && c.status;
  const rows = [];
  const age = c ? liveAge(c.age) : null, stale = isStale(age);
  if (s) {
    const ls = s.last_sample;
    rows.push(["state", `${s.state}${s.ready ? "" : " (not ready)"}`], ["mode", s.mode],
      ["scan", s.scan_open ? s.scan : "(none open)"],
      ["tile", `${s.tile_id} (${s.tile[0]}, ${s.tile[1]}) heading ${s.heading_deg}°`],
      ["progress", `${s.tiles_registered}${s.tiles_total ? " / " + s.tiles_total : ""} tiles, ${s.samples} samples, queue ${s.queue}`],
      ["running", s.current || "-"],
      ["last sample", ls ? `(${ls.tile[0]}, ${ls.tile[1]}): ${ls.valid}/72 valid, mean ${ls.mean_c} °C (${ls.min_c}..${ls.max_c}), settle ${ls.settle_s} s` : "-"],
      ["links", `box ${s.box}, DIO ${s.dio}, ARCOS ${c.arcos || "?"}, robot state ${s.robot_state}`],
      ["battery", c.battery_v !== null && c.battery_v !== undefined ? `${c.battery_v} V` : "-"],
      ["obstacles", String(s.obstacles)], ["errors", s.errors ? `${s.errors}: ${s.last_error}` : "0"],
      ["refused", s.rejected ? `${s.rejected}: ${s.last_reject}` : "0"],
      ["map", c.history || "the samples heard since the console started"],
      ["status age", `${fmtAge(age)}${stale ? " (stale: nothing from the cart's daemon)" : ""}`]);
  } else rows.push(["state", "no status from the cart's daemon"]);
  const tb = $("status").tBodies[0];
  while (tb.rows.length > rows.length) tb.deleteRow(-1);
  rows.forEach(([k, v], i) => {
    const tr = tb.rows[i] || tb.insertRow();
    while (tr.cells.length < 2) tr.insertCell();
    tr.dataset.key = k;
    if (tr.cells[0].textContent !== k) tr.cells[0].textContent = k;
    if (tr.cells[1].textContent !== v) tr.cells[1].textContent = v;
    tr.cells[1].className = stale ? "stale"
      : (k === "links" && /down|error/.test(v)) || (k === "errors" && v !== "0") ? "bad" : "";
  });
  const res = st.robot !== null ? `scanner:R${st.robot}` : null;
  const mine = showControl(res ? snap.control[res] : null, `you control R${st.robot}`, st.robot !== null,
                           snap.pages || [], res);
  for (const b of document.querySelectorAll("#pad button, .row button[data-cmd]")) b.disabled = !mine;
  const a = c && c.autoscan;
  $("auto-status").textContent = a ? `${a.name}: ${a.phase}, ${a.acquired}/${a.targets ?? "?"} tiles, ${a.obstacles.length} obstacle(s)${a.error ? " - " + a.error : ""}` : "-";
  // vision window
  const cam = snap.camera[String(st.robot)];
  const img = $("video");
  if (cam && session.connected && st.lastVideo !== st.robot) {      // (re)open the stream
    img.src = `/video/${st.robot}.mjpeg?n=${++st.videoOpened}`; st.lastVideo = st.robot;
  }
  const camAge = cam ? liveAge(cam.age) : null;
  $("video-text").textContent = cam ? `${cam.camera}: ${cam.frames} frames, ${cam.width}x${cam.height}, ${fmtAge(camAge)} ago` : "no camera frames";
  $("vision").classList.toggle("stale", isStale(camAge));
  showEvents(snap);
}

// ---- keys and the gamepad ----------------------------------------------------------------

const KEYS = { f: "forward", b: "backward", l: "turn-left", r: "turn-right",
               ArrowLeft: "nudge-left", ArrowRight: "nudge-right",
               ArrowUp: "nudge-forward", ArrowDown: "nudge-backward" };

document.addEventListener("keydown", (e) => {
  if (e.target && (e.target.tagName === "INPUT" || e.target.tagName === "SELECT")) return;
  if (e.ctrlKey || e.altKey || e.metaKey) return;    // the browser's shortcuts (Ctrl+R, Ctrl+F ...)
  const cmd = KEYS[e.key];
  if (!cmd) return;
  e.preventDefault();
  if (e.repeat) return;                     // one command per press
  stats.keys++;
  command(cmd);
});

// Gamepad (standard mapping): buttons A=f, B=b, X=acquire, LB=l, RB=r, Back=stop,
// Start=pause/resume; D-pad and the left stick (beyond 0.5) = nudges, repeated every
// 0.75 s while held. Edge-triggered: one command per press.
const PAD_BUTTONS = { 0: "forward", 1: "backward", 2: "acquire", 4: "turn-left", 5: "turn-right",
                      8: "stop", 12: "nudge-forward", 13: "nudge-backward", 14: "nudge-left", 15: "nudge-right" };
const REPEAT_MS = 750;
const pad = window.scannerGamepad = {
  held: {}, paused: false,
  poll(pads, now) {
    now = now === undefined ? performance.now() : now;
    const p = [...(pads || [])].find((x) => x && x.connected !== false);
    stats.gamepad = p ? p.id : null;
    $("gamepad").textContent = p ? `gamepad: ${p.id.slice(0, 24)}` : "no gamepad";
    if (!p) return;
    const want = {};
    p.buttons.forEach((b, i) => { if (PAD_BUTTONS[i] && (b.pressed || b.value > 0.5)) want[PAD_BUTTONS[i]] = "button"; });
    if (p.buttons[9] && p.buttons[9].pressed) want[this.paused ? "resume" : "pause"] = "button";
    const [ax, ay] = [p.axes[0] || 0, p.axes[1] || 0];
    if (ax < -0.5) want["nudge-left"] = "axis"; else if (ax > 0.5) want["nudge-right"] = "axis";
    if (ay < -0.5) want["nudge-forward"] = "axis"; else if (ay > 0.5) want["nudge-backward"] = "axis";
    for (const cmd of Object.keys(this.held)) if (!(cmd in want)) delete this.held[cmd];
    for (const cmd of Object.keys(want)) {
      const t = this.held[cmd];
      const nudge = cmd.startsWith("nudge");
      if (t === undefined || (nudge && now - t >= REPEAT_MS)) {
        this.held[cmd] = now;
        if (cmd === "pause" || cmd === "resume") this.paused = cmd === "pause";
        command(cmd);
      }
    }
  },
};

// ---- wiring -------------------------------------------------------------------------------

for (const b of document.querySelectorAll("button[data-cmd]")) b.onclick = () => command(b.dataset.cmd);
$("take-control").onclick = () => send({ type: "take", resource: `scanner:R${st.robot}` });
$("release-control").onclick = () => send({ type: "release", resource: `scanner:R${st.robot}` });
$("auto-start").onclick = () => send({ type: "autoscan", robot: st.robot, action: "start", name: $("scan-name").value.trim() });
$("auto-stop").onclick = () => send({ type: "autoscan", robot: st.robot, action: "stop" });
$("robot").onchange = () => { st.robot = Number($("robot").value); st.dirty = true; };
LEVELS.forEach((h, i) => { const o = document.createElement("option"); o.value = i; o.textContent = `${h} ft`; $("level").appendChild(o); });
$("level").value = "4";
$("level").onchange = () => { st.dirty = true; };
window.addEventListener("gamepadconnected", (e) => addEvent(`gamepad connected: ${e.gamepad.id}`, true));

function frame() {
  if (navigator.getGamepads) pad.poll(navigator.getGamepads());
  if (st.dirty) { st.dirty = false; draw(); }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
setInterval(renderStatus, 250);
loadLayout();
connect({
  stats,
  onMessage(m) {
    if (m.type === "snapshot") { st.snap = m; stats.snapshots++; st.dirty = true; }
    else if (m.type === "samples") {
      const list = st.samples[m.robot] || (st.samples[m.robot] = []);
      if (m.from === 0) list.length = 0;          // all of them again (read from the dataset)
      if (m.from === list.length) { list.push(...m.items); stats.samples += m.items.length; st.dirty = true; }
    }
  },
  // the server sends every sample again on reconnect; the video stream died with the socket
  onClose() { st.samples = {}; st.lastVideo = null; st.dirty = true; },
});
