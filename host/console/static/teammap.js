// The Team page's map: the robots in the common frame with axes in metres, the origin,
// a scale bar, pan (drag) and zoom (wheel; double-click fits the team again), each
// robot's trail, the layer depth as the disc's fill (keyed in the legend), neighbour
// edges, the measured speed and the commanded motion (velocity set-point, or the
// planner's acceleration), a stop marked on the robot it holds, the team localiser's
// estimate as a teal ring with its heading (faded when stale). The canvas's pixels
// follow its size on screen, so labels stay 12 px at 800x600 as at 1920x1080.
"use strict";

const TeamMap = (() => {
  const DEPTH_COLOURS = ["#90caf9", "#a5d6a7", "#fff59d", "#ffcc80", "#ef9a9a", "#ce93d8"];
  const M = { left: 46, bottom: 30, top: 8, right: 8 };   // axes margins (CSS px)
  const TRAIL_S = 60, TRAIL_DT = 0.5, TRAIL_DS = 0.05, FONT = "12px DejaVu Sans, sans-serif";
  const st = { auto: null, manual: null, trails: new Map(), drag: null, cv: null, css: [0, 0] };
  const stats = window.teamMapStats = { ticksX: [], ticksY: [], scaleBar: null, accelArrows: 0,
                                        velArrows: 0, stops: 0, trails: 0, pxPerM: 0, fontPx: 12,
                                        manual: false, teamMarks: 0 };

  function bestPose(r) { return r.fused && !r.stale.fused ? r.fused : (r.odo || r.truth || r.fused); }

  function fitBounds(robots) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const r of robots) for (const p of [r.odo, r.fused, r.truth, r.team]) {
      if (!p) continue;
      x0 = Math.min(x0, p[0] - r.r); x1 = Math.max(x1, p[0] + r.r);
      y0 = Math.min(y0, p[1] - r.r); y1 = Math.max(y1, p[1] + r.r);
    }
    if (!isFinite(x0)) return;
    const m = 0.8, want = { x0: x0 - m, y0: y0 - m, x1: x1 + m, y1: y1 + m };
    const v = st.auto;
    if (!v) { st.auto = want; return; }
    const k = 0.02;           // grow at once, shrink slowly: the picture does not jitter
    v.x0 = want.x0 < v.x0 ? want.x0 : v.x0 + k * (want.x0 - v.x0);
    v.y0 = want.y0 < v.y0 ? want.y0 : v.y0 + k * (want.y0 - v.y0);
    v.x1 = want.x1 > v.x1 ? want.x1 : v.x1 + k * (want.x1 - v.x1);
    v.y1 = want.y1 > v.y1 ? want.y1 : v.y1 + k * (want.y1 - v.y1);
  }

  // world -> CSS px: {s, cx, cy} (scale, world centre); the plot area inside the margins
  function transform(w, h) {
    const pw = w - M.left - M.right, ph = h - M.top - M.bottom;
    if (st.manual) return { ...st.manual, pw, ph };
    const v = st.auto;
    const s = Math.min(pw / (v.x1 - v.x0), ph / (v.y1 - v.y0));
    return { s, cx: (v.x0 + v.x1) / 2, cy: (v.y0 + v.y1) / 2, pw, ph };
  }

  function niceStep(span, n) {
    const raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const k of [1, 2, 5, 10]) if (k * p >= raw) return k * p;
    return 10 * p;
  }
  const fmtM = (v, step) => (step < 1 ? v.toFixed(step < 0.1 ? 2 : 1) : v.toFixed(0));

  let box = null;                // the canvas's size on screen, kept by a ResizeObserver
  function resize(cv) {          // backing store = size on screen x devicePixelRatio
    if (!box) {
      box = cv.getBoundingClientRect();
      new ResizeObserver(() => { box = cv.getBoundingClientRect(); }).observe(cv);
    }
    const r = box, dpr = window.devicePixelRatio || 1;
    const w = Math.max(200, Math.round(r.width)), h = Math.max(160, Math.round(r.height));
    if (cv.width !== Math.round(w * dpr) || cv.height !== Math.round(h * dpr)) {
      cv.width = Math.round(w * dpr); cv.height = Math.round(h * dpr);
    }
    st.css = [w, h];
    return dpr;
  }

  function drawAxes(g, T, X, Y, w, h) {
    const stepX = niceStep(T.pw / T.s, Math.max(2, Math.floor(T.pw / 90)));
    const stepY = niceStep(T.ph / T.s, Math.max(2, Math.floor(T.ph / 60)));
    const wx0 = T.cx - (T.pw / 2) / T.s, wx1 = T.cx + (T.pw / 2) / T.s;
    const wy0 = T.cy - (T.ph / 2) / T.s, wy1 = T.cy + (T.ph / 2) / T.s;
    g.strokeStyle = "#eceff1"; g.lineWidth = 1; g.beginPath();
    stats.ticksX = []; stats.ticksY = [];
    for (let x = Math.ceil(wx0 / stepX) * stepX; x <= wx1; x += stepX) {
      g.moveTo(X(x), M.top); g.lineTo(X(x), h - M.bottom); stats.ticksX.push(Number(x.toFixed(6)));
    }
    for (let y = Math.ceil(wy0 / stepY) * stepY; y <= wy1; y += stepY) {
      g.moveTo(M.left, Y(y)); g.lineTo(w - M.right, Y(y)); stats.ticksY.push(Number(y.toFixed(6)));
    }
    g.stroke();
    g.strokeStyle = "#90a4ae"; g.strokeRect(M.left, M.top, w - M.left - M.right, h - M.top - M.bottom);
    g.fillStyle = "#37474f"; g.font = FONT; g.textAlign = "center"; g.textBaseline = "top";
    for (const x of stats.ticksX) g.fillText(fmtM(x, stepX), X(x), h - M.bottom + 3);
    g.textAlign = "right"; g.textBaseline = "middle";
    for (const y of stats.ticksY) g.fillText(fmtM(y, stepY), M.left - 4, Y(y));
    g.textAlign = "left"; g.textBaseline = "bottom";
    g.fillText("x [m]", w - M.right - 40, h - 1);
    g.save(); g.translate(11, M.top + 34); g.rotate(-Math.PI / 2); g.textAlign = "right";
    g.fillText("y [m]", 0, 0); g.restore();
    // the origin of the common frame (the team file's start poses are given in it)
    if (wx0 <= 0 && 0 <= wx1 && wy0 <= 0 && 0 <= wy1) {
      g.strokeStyle = "#455a64"; g.lineWidth = 1.5; g.beginPath();
      g.moveTo(X(0), Y(0)); g.lineTo(X(0) + 24, Y(0)); g.moveTo(X(0), Y(0)); g.lineTo(X(0), Y(0) - 24);
      g.stroke(); g.lineWidth = 1;
      g.fillStyle = "#455a64"; g.textBaseline = "top"; g.textAlign = "left";
      g.fillText("origin", X(0) + 3, Y(0) + 2);
    }
  }

  function drawScaleBar(g, T, w, h) {
    const len = niceStep(110 / T.s, 1), px = len * T.s;
    const x1 = w - M.right - 10, x0 = x1 - px, y = h - M.bottom - 12;
    g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(x0 - 6, y - 18, px + 12, 26);
    g.strokeStyle = "#263238"; g.lineWidth = 3; g.beginPath();
    g.moveTo(x0, y - 5); g.lineTo(x0, y); g.lineTo(x1, y); g.lineTo(x1, y - 5); g.stroke(); g.lineWidth = 1;
    g.fillStyle = "#263238"; g.textAlign = "center"; g.textBaseline = "bottom"; g.font = FONT;
    const label = len >= 1 ? `${len} m` : `${Math.round(len * 100)} cm`;
    g.fillText(label, (x0 + x1) / 2, y - 3);
    stats.scaleBar = { m: len, px, label };
  }

  function arrow(g, x, y, th, len, colour, dashed) {
    if (!isFinite(len) || Math.abs(len) < 2) return false;
    const ex = x + len * Math.cos(th), ey = y - len * Math.sin(th), d = Math.sign(len);
    g.strokeStyle = colour; g.fillStyle = colour; g.setLineDash(dashed ? [5, 3] : []); g.lineWidth = 2;
    g.beginPath(); g.moveTo(x, y); g.lineTo(ex, ey); g.stroke(); g.setLineDash([]);
    const a = th + (d < 0 ? Math.PI : 0), hl = 7;
    g.beginPath(); g.moveTo(ex, ey);
    g.lineTo(ex - hl * Math.cos(a - 0.45), ey + hl * Math.sin(a - 0.45));
    g.lineTo(ex - hl * Math.cos(a + 0.45), ey + hl * Math.sin(a + 0.45)); g.closePath(); g.fill();
    g.lineWidth = 1;
    return true;
  }

  function trail(r, t) {
    const p = r.truth || bestPose(r);
    if (!p) return;
    let tr = st.trails.get(r.id);
    if (!tr) st.trails.set(r.id, tr = []);
    const last = tr[tr.length - 1];
    // a point every 0.5 s at most, once moved 5 cm: <= 120 points per robot and minute
    if (!last || (t - last[0] >= TRAIL_DT && Math.hypot(p[0] - last[1], p[1] - last[2]) > TRAIL_DS))
      tr.push([t, p[0], p[1]]);
    while (tr.length && t - tr[0][0] > TRAIL_S) tr.shift();
  }

  function drawRobot(g, r, X, Y, s) {
    const rad = Math.max(3, r.r * s);
    if (r.team) {    // team estimate: solid teal ring and heading, faded when stale
      const tx = X(r.team[0]), ty = Y(r.team[1]);
      g.strokeStyle = "#00897b"; g.lineWidth = 2; g.globalAlpha = r.stale.team ? 0.35 : 1.0;
      g.beginPath(); g.arc(tx, ty, rad + 2, 0, 2 * Math.PI); g.stroke();
      g.beginPath(); g.moveTo(tx, ty);
      g.lineTo(tx + (rad + 2) * Math.cos(r.team[2]), ty - (rad + 2) * Math.sin(r.team[2])); g.stroke();
      g.globalAlpha = 1.0; g.lineWidth = 1;
      stats.teamMarks++;
    }
    if (r.fused) {   // fused: dashed orange outline
      g.strokeStyle = "#ef6c00"; g.setLineDash([3, 3]);
      g.beginPath(); g.arc(X(r.fused[0]), Y(r.fused[1]), rad, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
    }
    const p = r.odo || r.truth;
    if (!p) { if (r.truth) markTruth(g, X(r.truth[0]), Y(r.truth[1])); return; }
    const x = X(p[0]), y = Y(p[1]);
    g.fillStyle = r.depth === undefined ? "#e0e0e0" : DEPTH_COLOURS[Math.min(r.depth, DEPTH_COLOURS.length - 1)];
    g.globalAlpha = r.stale.state ? 0.35 : 1.0;
    g.beginPath(); g.arc(x, y, rad, 0, 2 * Math.PI); g.fill();
    g.strokeStyle = r.odo ? "#1565c0" : "#2e7d32"; g.stroke();
    g.beginPath(); g.moveTo(x, y); g.lineTo(x + rad * Math.cos(p[2]), y - rad * Math.sin(p[2])); g.stroke();
    g.globalAlpha = 1.0;
    const c = r.cmd;
    if (arrow(g, x, y, p[2], (r.v || 0) * 2.5 * s, "#37474f", false)) stats.velArrows++;  // 2.5 s of travel
    if (c && c.mode === "velocity" && arrow(g, x, y, p[2], c.v * 2.5 * s, "#c62828", true)) stats.velArrows++;
    else if (c && c.mode === "wheel" && arrow(g, x, y, p[2], 0.5 * (c.left + c.right) * 2.5 * s, "#c62828", true))
      stats.velArrows++;
    else if (c && c.mode === "accel" && arrow(g, x, y, p[2], c.a * 2.0 * s, "#8e24aa", false))
      stats.accelArrows++;                 // 1 m/s² drawn 2 m long
    if (c && (c.mode === "stop" || c.mode === "estop")) {   // held by a stop: a red ring
      g.strokeStyle = "#c62828"; g.lineWidth = 3;
      g.beginPath(); g.arc(x, y, rad + 4, 0, 2 * Math.PI); g.stroke(); g.lineWidth = 1;
      stats.stops++;
    }
    g.fillStyle = "#000"; g.font = FONT; g.textAlign = "left"; g.textBaseline = "alphabetic";
    g.fillText(String(r.id) + (r.depth !== undefined ? ":" + r.depth : ""), x + rad + 3, y - 3);
    if (r.truth) markTruth(g, X(r.truth[0]), Y(r.truth[1]));
  }

  function draw(cv, snap) {
    const dpr = resize(cv), [w, h] = st.css, g = cv.getContext("2d");
    const robots = snap.robots, now = snap.utime / 1e6;
    fitBounds(robots);
    for (const r of robots) trail(r, now);
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    if (!st.auto) return false;
    const T = transform(w, h), ox = M.left + T.pw / 2, oy = M.top + T.ph / 2;
    const X = (x) => ox + (x - T.cx) * T.s, Y = (y) => oy - (y - T.cy) * T.s;
    stats.pxPerM = T.s; stats.manual = !!st.manual;
    drawAxes(g, T, X, Y, w, h);
    g.save(); g.beginPath(); g.rect(M.left, M.top, T.pw, T.ph); g.clip();
    g.strokeStyle = "rgba(96,125,139,0.45)"; g.lineWidth = 1.5; stats.trails = 0;   // trails
    g.beginPath();
    for (const tr of st.trails.values()) {
      if (tr.length < 2) continue;
      g.moveTo(X(tr[0][1]), Y(tr[0][2]));
      for (const q of tr) g.lineTo(X(q[1]), Y(q[2]));
      stats.trails++;
    }
    g.stroke();
    const byId = new Map(robots.map((r) => [r.id, r]));     // neighbour edges, each once
    g.strokeStyle = "#9e9e9e"; g.lineWidth = 1; g.beginPath();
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
    stats.accelArrows = 0; stats.velArrows = 0; stats.stops = 0; stats.teamMarks = 0;
    for (const r of robots) drawRobot(g, r, X, Y, T.s);
    g.restore();
    drawScaleBar(g, T, w, h);
    if (snap.stop_all.engaged) {
      g.fillStyle = "rgba(198,40,40,0.85)"; g.font = "bold 18px DejaVu Sans, sans-serif";
      g.textAlign = "left"; g.textBaseline = "top";
      // engaged is what the console sent; done is what every robot's own state says
      g.fillText(snap.stop_all.done ? "STOP-ALL: EVERY ROBOT AT REST"
        : `STOP-ALL SENT: ${(snap.stop_all.not_stopped || []).length} NOT AT REST`,
        M.left + 8, M.top + 6);
    }
    return true;
  }

  // ---- pan and zoom -------------------------------------------------------------------
  function current() {
    const [w, h] = st.css;
    return transform(w, h);
  }
  function attach(cv, redraw) {
    st.cv = cv;
    cv.addEventListener("wheel", (e) => {
      if (!st.auto) return;
      e.preventDefault();
      const T = current(), r = cv.getBoundingClientRect();
      const mx = e.clientX - r.left - M.left - T.pw / 2, my = e.clientY - r.top - M.top - T.ph / 2;
      const wx = T.cx + mx / T.s, wy = T.cy - my / T.s;         // the point under the cursor stays
      const k = Math.exp(-e.deltaY * 0.0015), s = Math.max(2, Math.min(2000, T.s * k));
      st.manual = { s, cx: wx - mx / s, cy: wy + my / s };
      redraw();
    }, { passive: false });
    cv.addEventListener("mousedown", (e) => { if (st.auto) st.drag = { x: e.clientX, y: e.clientY, T: current() }; });
    window.addEventListener("mouseup", () => { st.drag = null; });
    window.addEventListener("mousemove", (e) => {
      const d = st.drag;
      if (!d) return;
      st.manual = { s: d.T.s, cx: d.T.cx - (e.clientX - d.x) / d.T.s, cy: d.T.cy + (e.clientY - d.y) / d.T.s };
      redraw();
    });
    cv.addEventListener("dblclick", () => { st.manual = null; redraw(); });
  }
  function fit() { st.manual = null; }
  function view() { const T = current(); return { s: T.s, cx: T.cx, cy: T.cy }; }

  // the depth key, built from the colours the map uses
  function legend(el) {
    el.innerHTML = "";
    DEPTH_COLOURS.forEach((c, i) => {
      const s = document.createElement("span");
      s.innerHTML = `<i class="dot" style="background:${c}"></i>${i === 0 ? "0 (outer layer)" : i}${i === DEPTH_COLOURS.length - 1 ? "+" : ""}`;
      el.appendChild(s);
    });
    const s = document.createElement("span");
    s.innerHTML = `<i class="dot" style="background:#e0e0e0"></i>no depth heard`;
    el.appendChild(s);
  }

  return { draw, attach, fit, view, legend, bestPose, DEPTH_COLOURS };
})();
