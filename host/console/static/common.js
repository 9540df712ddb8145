// Shared by the console's pages (team.html, scanner.html), loaded before each page's
// own script: the WebSocket session (heartbeat, reconnect, replies), the events list,
// the control pill and the ground-truth mark on the canvas.
"use strict";

const $ = (id) => document.getElementById(id);

const session = { ws: null, client: null, hbTimer: null, events: 0 };

function send(obj) {
  if (session.ws && session.ws.readyState === WebSocket.OPEN) { session.ws.send(JSON.stringify(obj)); return true; }
  return false;
}

// page: { stats (gets lastReply), onMessage(m) for the page's own messages, onClose() after a drop }
function connect(page) {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  session.ws = ws;
  ws.onopen = () => { $("conn-status").textContent = "connected"; $("conn-status").className = "pill up"; };
  ws.onclose = () => {
    $("conn-status").textContent = "disconnected"; $("conn-status").className = "pill down";
    clearInterval(session.hbTimer); session.client = null;
    if (page.onClose) page.onClose();
    setTimeout(() => connect(page), 1000);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "welcome") {
      session.client = m.client;
      clearInterval(session.hbTimer);
      session.hbTimer = setInterval(() => send({ type: "hb" }), m.heartbeat_s * 1000);
    } else if (m.type === "reply") {
      page.stats.lastReply = m;
      if (!m.ok) addEvent("refused: " + m.text, true);
    } else page.onMessage(m);
  };
}

function addEvent(text, local) {
  const li = document.createElement("li");
  li.textContent = text;
  if (local) li.className = "local";
  const ol = $("events");
  ol.insertBefore(li, ol.firstChild);
  while (ol.children.length > 30) ol.removeChild(ol.lastChild);
}

// the console's events in a snapshot that this page has not shown yet
function showEvents(snap) {
  for (const e of snap.events) if (e.n > session.events) { session.events = e.n; addEvent(e.text, false); }
}

// The control pill and the take/release buttons for one resource's holder (or none);
// returns whether this page holds it.
function showControl(holder, mineText, canTake = true) {
  const mine = !!holder && holder.client === session.client;
  const cs = $("control-status");
  cs.textContent = mine ? mineText : holder ? `watching (${holder.name} has control)` : "watching";
  cs.className = mine ? "pill mine" : "pill";
  $("take-control").disabled = mine || !canTake;
  $("release-control").disabled = !mine;
  return mine;
}

function markTruth(g, x, y) {     // ground truth (simulation): a green cross
  g.strokeStyle = "#2e7d32"; g.lineWidth = 2; g.beginPath();
  g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x - 5, y + 5); g.lineTo(x + 5, y - 5);
  g.stroke(); g.lineWidth = 1;
}
