// Scanner page: every RMMT cart of the console. The localisation window draws the
// layout, every cart (its colour, its robot id; grey once it stops reporting) and every
// tile any cart scanned, coloured by the chosen level's temperature; a panel per cart
// (state, tile, progress, links and freshness, refusals). The keys (f, b, l, r, arrows),
// buttons and a gamepad (Gamepad API) command the ONE selected cart, through the
// console, to the page that holds its control (scanner:R<id>).
"use strict";

const st = {
  snap: null, robot: null, layout: null, marks: "",
  samples: {},          // robot -> [sample], in order
  dirty: true, framePending: false, cartsKey: null, lastVideo: null, videoOpened: 0,
};
const fmtAge = (a) => a === null ? "never" : `${a.toFixed(1)} s`;
const stats = window.scannerStats = {
  snapshots: 0, samples: 0, sent: [], lastReply: null, draws: 0, keys: 0, gamepad: null,
  videoErrors: 0,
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
    if (r.ok) { st.layout = await r.json(); redraw(); }
  } catch (e) { /* no layout: tiles from the samples only */ }
}

// a cart's freshness as of now: {age, stale, text}
function freshness(c) {
  const age = liveAge(c.age);
  if (age === null) return { age, stale: true, text: "no status yet" };
  if (!isStale(age)) return { age, stale: false, text: "live" };   // (the age: "Status of"; fewer repaints)
  return { age, stale: true, text: `no status for ${Math.round(age)} s` };
}

// what the map draws of each cart (recomputed at 4 Hz with the panels: a silent cart
// greys while no snapshot changes)
function cartMarks(snap) {
  if (!snap) return [];
  return Object.values(snap.scanner).map((c) => {
    const f = freshness(c);
    return { cart: c, stale: f.stale, label: f.stale ? `R${c.id}: ${f.text}` : `R${c.id}` };
  });
}

function draw() {
  const level = Number($("level").value || 0);
  Heatmap.draw($("floor"), st.layout, st.samples, level, cartMarks(st.snap), st.robot);
  Heatmap.drawScale($("scale"));
  const counts = Object.entries(st.samples).filter(([, l]) => l.length);
  const n = counts.reduce((a, [, l]) => a + l.length, 0);
  setText($("scale-text"), n ? `${n} samples (${counts.map(([r, l]) => `R${r} ${l.length}`).join(", ")})` : "no samples yet");
  if (hover.at) showHover();
  stats.draws++;
}

// the hover read-out: tile name, value at the chosen level, time, sensor status
const hover = { at: null };
function showHover() {
  const [x, y] = hover.at, box = $("hover"), lv = $("level");
  box.textContent = Heatmap.describe(x, y, st.layout, Number(lv.value || 0), lv.selectedOptions[0].textContent);
  box.hidden = false;
  window.heatmapStats.hover = box.textContent;
}

// ---- status, control ------------------------------------------------------------------

function cartOf(snap) { return snap && st.robot !== null ? snap.scanner[String(st.robot)] : null; }

function select(rid) {
  st.robot = rid; $("robot").value = String(rid); redraw();
  renderStatus();
}

// one panel per cart: state, tile, progress n/N, links and freshness, refusals in words
function cartRows(c, f, holder) {
  const s = c.status;
  if (!s) return [["state", "no status from the cart's daemon"], ["freshness", f.text]];
  return [["state", `${s.state}${s.ready ? "" : " (not ready)"}${s.scan_open ? ", scan " + s.scan : ""}`],
    ["tile", `${s.tile_id} (${s.tile[0]}, ${s.tile[1]}) heading ${s.heading_deg}°`],
    ["progress", `${s.tiles_registered} / ${s.tiles_total || "?"} tiles`],
    ["links", `box ${s.box}, DIO ${s.dio}, ARCOS ${c.arcos || "?"}`],
    ["freshness", f.text], ["refused", c.refusal || "none"],
    ["control", holder ? (holder.client === session.client ? "you" : holder.name) : "nobody"],
    ...(c.autoscan ? [["autonomous", `${c.autoscan.phase}, ${c.autoscan.acquired}/${c.autoscan.targets ?? "?"} tiles`]] : [])];
}

function renderCarts(snap) {
  const box = $("carts"), ids = Object.keys(snap.scanner);
  if (box.dataset.ids !== ids.join(",")) {
    box.dataset.ids = ids.join(","); box.innerHTML = "";
    if (!ids.length) box.innerHTML = '<p class="note">no cart known yet</p>';
    for (const id of ids) {
      const p = document.createElement("div");
      p.className = "cartpanel"; p.dataset.robot = id;
      p.style.borderLeftColor = Heatmap.cartColour(Number(id));
      p.innerHTML = `<div class="head"><i class="swatch"></i><span>R${id}</span><span class="holder"></span></div><table><tbody></tbody></table>`;
      p.querySelector(".swatch").style.background = Heatmap.cartColour(Number(id));
      p.onclick = () => select(Number(id));
      box.appendChild(p);
    }
  }
  let marks = "";
  for (const p of box.querySelectorAll(".cartpanel")) {
    const c = snap.scanner[p.dataset.robot], f = freshness(c);
    const holder = snap.control[`scanner:R${c.id}`];
    if (p.classList.contains("stale") !== f.stale) p.classList.toggle("stale", f.stale);
    if (p.classList.contains("selected") !== (c.id === st.robot)) p.classList.toggle("selected");
    setText(p.querySelector(".holder"), c.id === st.robot ? "commands go here" : "");
    const tb = p.querySelector("tbody"), rows = cartRows(c, f, holder);
    while (tb.rows.length > rows.length) tb.deleteRow(-1);
    rows.forEach(([k, v], i) => {
      const tr = tb.rows[i] || tb.insertRow();
      while (tr.cells.length < 2) tr.insertCell();
      tr.dataset.key = k; setText(tr.cells[0], k); setText(tr.cells[1], v);
      const cls = !f.stale && ((k === "links" && /down|error/.test(v)) || (k === "refused" && v !== "none")) ? "bad" : "";
      setClass(tr.cells[1], cls);
    });
    marks += `${c.id}:${f.stale}:${f.stale ? Math.round(f.age ?? -1) : ""};`;
  }
  if (marks !== st.marks) { st.marks = marks; redraw(); }     // the map's grey carts and their ages
}

// the selected cart's full status
function renderDetail(c) {
  const s = c && c.status, rows = [];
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
    setText(tr.cells[0], k); setText(tr.cells[1], v);
    setClass(tr.cells[1], stale ? "stale"
      : (k === "links" && /down|error/.test(v)) || (k === "errors" && v !== "0") ? "bad" : "");
  });
}

function renderStatus() {
  const snap = st.snap;
  if (!snap) return;
  const sel = $("robot"), ids = Object.keys(snap.scanner);
  if (sel.dataset.ids !== ids.join(",")) {
    sel.dataset.ids = ids.join(","); sel.innerHTML = "";
    for (const id of ids) { const o = document.createElement("option"); o.value = id; o.textContent = "R" + id; sel.appendChild(o); }
    if (st.robot !== null) sel.value = String(st.robot);
  }
  if (st.robot === null && ids.length) { st.robot = Number(ids[0]); sel.value = ids[0]; redraw(); }
  const colour = st.robot === null ? "#556" : Heatmap.cartColour(st.robot);
  $("robot-swatch").style.background = colour;
  setText($("cmd-robot"), st.robot === null ? "-" : `R${st.robot}`);
  $("cmd-robot").style.color = colour;
  setText($("status-robot"), st.robot === null ? "-" : `R${st.robot}`);
  renderCarts(snap);
  const c = cartOf(snap);
  renderDetail(c);
  const res = st.robot !== null ? `scanner:R${st.robot}` : null;
  const mine = showControl(res ? snap.control[res] : null, `you control R${st.robot}`, st.robot !== null,
                           snap.pages || [], res);
  for (const b of document.querySelectorAll("#pad button, .row button[data-cmd]")) b.disabled = !mine;
  const a = c && c.autoscan;
  setText($("auto-status"), a ? `${a.name}: ${a.phase}, ${a.acquired}/${a.targets ?? "?"} tiles, ${a.obstacles.length} obstacle(s)${a.error ? " - " + a.error : ""}` : "-");
  // vision window
  const cam = snap.camera[String(st.robot)];
  const img = $("video");
  if (cam && session.connected && st.lastVideo !== st.robot) {      // (re)open the stream
    img.src = `/video/${st.robot}.mjpeg?n=${++st.videoOpened}`; st.lastVideo = st.robot;
  } else if (!cam && st.lastVideo !== null && st.lastVideo !== st.robot) {   // not another cart's camera
    img.removeAttribute("src"); st.lastVideo = null;
  }
  const camAge = cam ? liveAge(cam.age) : null;
  setText($("video-text"), cam ? `${cam.camera}: ${cam.frames} frames, ${cam.width}x${cam.height}, ${fmtAge(camAge)} ago` : "no camera frames");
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
    setText($("gamepad"), p ? `gamepad: ${p.id.slice(0, 24)}` : "no gamepad");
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
$("robot").onchange = () => select(Number($("robot").value));
LEVELS.forEach((h, i) => { const o = document.createElement("option"); o.value = i; o.textContent = `${h} ft`; $("level").appendChild(o); });
$("level").value = "4";
$("level").onchange = () => { redraw(); };
$("scale-min").value = Heatmap.DEFAULT_SCALE[0]; $("scale-max").value = Heatmap.DEFAULT_SCALE[1];
$("scale-min").onchange = $("scale-max").onchange = () => {
  if (!Heatmap.setScale(Number($("scale-min").value), Number($("scale-max").value)))
    addEvent("colour scale: max must exceed min by at least 0.5 °C", true);
  redraw();
};
$("scale-fit").onclick = () => {
  if (Heatmap.fit(st.samples)) { $("scale-min").value = Heatmap.scale.lo; $("scale-max").value = Heatmap.scale.hi; }
  redraw();
};
$("scale-reset").onclick = () => {
  Heatmap.setScale(...Heatmap.DEFAULT_SCALE);
  $("scale-min").value = Heatmap.DEFAULT_SCALE[0]; $("scale-max").value = Heatmap.DEFAULT_SCALE[1];
  redraw();
};
$("floor").addEventListener("mousemove", (e) => {
  const cv = $("floor"), r = cv.getBoundingClientRect();
  const at = Heatmap.tileAt((e.clientX - r.left) * cv.width / r.width, (e.clientY - r.top) * cv.height / r.height);
  hover.at = at;
  if (at) { showHover(); const box = $("hover"); box.style.left = `${e.pageX + 14}px`; box.style.top = `${e.pageY + 14}px`; }
  else $("hover").hidden = true;
});
$("floor").addEventListener("mouseleave", () => { hover.at = null; $("hover").hidden = true; });
// a video stream that fails (opened while the console was still coming back, a dropped
// link) is opened again by the next status render, while the console has camera frames
$("video").addEventListener("error", () => { st.lastVideo = null; stats.videoErrors++; });
window.addEventListener("gamepadconnected", (e) => { addEvent(`gamepad connected: ${e.gamepad.id}`, true); wake(); });

// An animation frame when the map has something new to draw, and every frame while a
// gamepad is connected (the Gamepad API is polled): an idle page renders no frames.
function wake() { if (!st.framePending) { st.framePending = true; requestAnimationFrame(frame); } }
function redraw() { st.dirty = true; wake(); }
function frame() {
  st.framePending = false;
  const pads = navigator.getGamepads ? [...navigator.getGamepads()] : [];
  pad.poll(pads);
  if (st.dirty) { st.dirty = false; draw(); }
  if (pads.some((p) => p && p.connected !== false)) wake();
}
wake();
setInterval(() => renderStatus(), 250);      // looked up each time (bench_scanner_page times it)
loadLayout();
connect({
  stats,
  onMessage(m) {
    if (m.type === "snapshot") {
      st.snap = m; stats.snapshots++;
      const key = Heatmap.cartsKey(cartMarks(m));    // 20 a second; the carts change less often
      if (key !== st.cartsKey) { st.cartsKey = key; redraw(); }
    }
    else if (m.type === "samples") {
      const list = st.samples[m.robot] || (st.samples[m.robot] = []);
      if (m.from === 0) list.length = 0;          // all of them again (read from the dataset)
      if (m.from === list.length) { list.push(...m.items); stats.samples += m.items.length; redraw(); }
    }
  },
  // the server sends every sample again on reconnect; the video stream died with the socket
  onClose() { st.samples = {}; st.lastVideo = null; redraw(); },
});
