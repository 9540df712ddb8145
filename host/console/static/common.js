// Shared by the console's pages (team.html, scanner.html), loaded before each page's
// own script: the WebSocket session (heartbeat, reconnect, replies), the events list,
// the control pill, freshness (ages that keep growing while nothing arrives; the whole
// page greyed and its controls disabled while disconnected) and the ground-truth mark
// on the canvas.
"use strict";

const $ = (id) => document.getElementById(id);
// the renderers run a few times a second: a text or class written only when it changes
// (an element's textContent written, even with the same text, is laid out and painted again)
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
function setClass(el, cls) { if (el.className !== cls) el.className = cls; }

const session = { ws: null, client: null, hbTimer: null, events: 0, mayControl: false,
                  connected: false, boot: null, staleS: 1.0, snapAt: null, signed: true };

function send(obj) {
  if (session.connected && session.ws && session.ws.readyState === WebSocket.OPEN) {
    session.ws.send(JSON.stringify(obj)); return true;
  }
  addEvent("not sent: the console is disconnected", true);
  return false;
}

// seconds since the newest snapshot arrived (Infinity before the first)
function sinceSnapshot() { return session.snapAt === null ? Infinity : (performance.now() - session.snapAt) / 1000; }
// an age the server gave in the newest snapshot, as of now
function liveAge(age) { return age === null || age === undefined ? null : age + sinceSnapshot(); }
function isStale(age) { return age === null || !(age <= session.staleS); }

// while disconnected every control is disabled (nothing it sends would arrive); the
// page's renderers apply their own rules again once connected
function setOffline(offline) {
  document.body.classList.toggle("offline", offline);
  for (const el of document.querySelectorAll("header button, aside button")) {
    if (offline && !el.disabled) { el.disabled = true; el.dataset.offline = "1"; }
    else if (!offline && el.dataset.offline) { el.disabled = false; delete el.dataset.offline; }
  }
}

function showSigning() {
  const p = $("sign-status");
  if (!p) return;
  p.hidden = session.signed;
  p.textContent = "UNSIGNED: robots that verify signatures refuse this console's commands";
}

// page: { stats (gets lastReply), onMessage(m) for the page's own messages, onClose() after a drop }
function connect(page) {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  session.ws = ws;
  ws.onopen = () => { $("conn-status").textContent = "connected"; $("conn-status").className = "pill up"; };
  ws.onclose = () => {
    $("conn-status").textContent = "disconnected: nothing shown is live"; $("conn-status").className = "pill down";
    clearInterval(session.hbTimer); session.client = null; session.connected = false;
    setOffline(true);
    if (page.onClose) page.onClose();
    setTimeout(() => connect(page), 1000);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "welcome") {
      if (session.boot !== null && m.boot !== session.boot) {   // a new console process
        session.events = 0;                                     // its event numbers restart
        addEvent("the console restarted: control was lost, take it again", true);
        if (page.onRestart) page.onRestart();
      }
      session.boot = m.boot;
      session.client = m.client;
      session.mayControl = !!m.may_control;
      session.staleS = m.stale_s || session.staleS;
      session.signed = m.signed !== false;
      session.connected = true;
      showSigning();
      setOffline(false);
      clearInterval(session.hbTimer);
      session.hbTimer = setInterval(() => send({ type: "hb" }), m.heartbeat_s * 1000);
    } else if (m.type === "reply") {
      page.stats.lastReply = m;
      if (!m.ok) addEvent("refused: " + m.text, true);
    } else {
      if (m.type === "snapshot") session.snapAt = performance.now();
      page.onMessage(m);
    }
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

// The control pill and the take/release buttons for one resource's holder (or none),
// and the hand-over to another page with the token; returns whether this page holds it.
function showControl(holder, mineText, canTake = true, pages = [], resource = null) {
  const cs = $("control-status");
  if (!session.connected) {            // what the console thinks is unknown now
    setText(cs, "disconnected: control unknown"); setClass(cs, "pill down");
    $("take-control").disabled = true; $("release-control").disabled = true;
    showHandover([], null);
    return false;
  }
  const mine = !!holder && holder.client === session.client;
  const why = session.mayControl ? "" : "no token: watching only";
  setText(cs, mine ? mineText : holder ? `watching (${holder.name} has control${why ? "; " + why : ""})`
    : why ? `watching (${why})` : "watching");
  const title = session.mayControl ? "" : "open the address with ?token= that the console printed at start to control";
  if (cs.title !== title) cs.title = title;
  setClass(cs, mine ? "pill mine" : "pill");
  $("take-control").disabled = mine || !canTake || !session.mayControl;
  $("release-control").disabled = !mine;
  showHandover(mine ? pages.filter((p) => p.client !== session.client) : [], resource);
  return mine;
}

function showHandover(others, resource) {
  const sel = $("handover-to"), btn = $("handover");
  if (!sel) return;
  const want = others.map((p) => `${p.client}:${p.name}`).join("|");
  if (sel.dataset.list !== want) {
    sel.dataset.list = want; sel.innerHTML = "";
    for (const p of others) {
      const o = document.createElement("option"); o.value = p.client; o.textContent = p.name; sel.appendChild(o);
    }
  }
  sel.hidden = btn.hidden = others.length === 0;
  btn.onclick = () => send({ type: "handover", resource, to: sel.value });
}

function markTruth(g, x, y) {     // ground truth (simulation): a green cross
  g.strokeStyle = "#2e7d32"; g.lineWidth = 2; g.beginPath();
  g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x - 5, y + 5); g.lineTo(x + 5, y - 5);
  g.stroke(); g.lineWidth = 1;
}
