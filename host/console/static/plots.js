// The Team page's plots over the last minute: the robots' speed (team mean and fastest,
// measured) and the smallest gap between two robots (centre distance minus both radii;
// from the simulator's ground truth when there is one, else the best pose), sampled from
// the snapshots 4 times a second, redrawn twice a second.
"use strict";

const Plots = (() => {
  const WINDOW_S = 60, SAMPLE_S = 0.25;
  const hist = [];                 // [t, mean |v|, max |v|, min gap, pair]
  const stats = window.plotStats = { samples: 0, lastGap: null, lastPair: null, lastMaxV: null };

  function minGap(robots) {
    let best = Infinity, pair = null;
    const ps = robots.map((r) => [r, r.truth || TeamMap.bestPose(r)]).filter(([, p]) => p);
    for (let i = 0; i < ps.length; i++) for (let j = i + 1; j < ps.length; j++) {
      const [a, p] = ps[i], [b, q] = ps[j];
      const d = Math.hypot(p[0] - q[0], p[1] - q[1]) - a.r - b.r;
      if (d < best) { best = d; pair = [a.id, b.id]; }
    }
    return [isFinite(best) ? best : null, pair];
  }

  function add(snap) {
    const t = snap.utime / 1e6, last = hist[hist.length - 1];
    if (last && t - last[0] < SAMPLE_S) return;
    const vs = snap.robots.map((r) => Math.abs(r.v_truth ?? r.v ?? NaN)).filter(isFinite);
    const mean = vs.length ? vs.reduce((a, b) => a + b, 0) / vs.length : null;
    const max = vs.length ? Math.max(...vs) : null;
    const [gap, pair] = minGap(snap.robots);
    hist.push([t, mean, max, gap, pair]);
    while (hist.length && t - hist[0][0] > WINDOW_S) hist.shift();
    stats.samples++; stats.lastGap = gap; stats.lastPair = pair; stats.lastMaxV = max;
  }

  function plot(cv, series, unit, refs) {
    const r = cv.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    const w = Math.max(150, Math.round(r.width)), h = Math.max(80, Math.round(r.height));
    if (cv.width !== w * dpr || cv.height !== h * dpr) { cv.width = w * dpr; cv.height = h * dpr; }
    const g = cv.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0); g.clearRect(0, 0, w, h);
    const L = 42, B = 18, T = 6, R = 6, pw = w - L - R, ph = h - T - B;
    const t1 = hist.length ? hist[hist.length - 1][0] : 0, t0 = t1 - WINDOW_S;
    let lo = Infinity, hi = -Infinity;
    for (const [, k] of series) for (const q of hist) if (q[k] !== null) { lo = Math.min(lo, q[k]); hi = Math.max(hi, q[k]); }
    for (const [v] of refs) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 0.1) hi = lo + 0.1;
    const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
    const X = (t) => L + (t - t0) / WINDOW_S * pw, Y = (v) => T + (hi - v) / (hi - lo) * ph;
    g.font = "11px DejaVu Sans, sans-serif"; g.fillStyle = "#37474f"; g.strokeStyle = "#cfd8dc";
    g.strokeRect(L, T, pw, ph);
    g.textAlign = "right"; g.textBaseline = "middle";
    for (const v of [lo + pad, (lo + hi) / 2, hi - pad]) g.fillText(`${v.toFixed(2)}`, L - 3, Y(v));
    g.textAlign = "center"; g.textBaseline = "top";
    for (const s of [60, 45, 30, 15]) g.fillText(`-${s} s`, X(t1 - s), T + ph + 3);
    g.textAlign = "right"; g.fillText("now", L + pw, T + ph + 3);
    g.save(); g.translate(9, T + ph / 2); g.rotate(-Math.PI / 2); g.textBaseline = "middle";
    g.fillText(unit, 0, 0); g.restore();
    for (const [v, col, label] of refs) {
      g.strokeStyle = col; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(L + pw, Y(v)); g.stroke();
      g.setLineDash([]); g.fillStyle = col; g.textAlign = "left"; g.textBaseline = "bottom"; g.fillText(label, L + 4, Y(v) - 1);
    }
    for (const [col, k, width] of series) {
      g.strokeStyle = col; g.lineWidth = width; g.beginPath();
      let on = false;
      for (const q of hist) {
        if (q[k] === null) { on = false; continue; }
        if (on) g.lineTo(X(q[0]), Y(q[k])); else g.moveTo(X(q[0]), Y(q[k]));
        on = true;
      }
      g.stroke(); g.lineWidth = 1;
    }
  }

  function draw() {
    plot($("plot-speed"), [["#90a4ae", 1, 1.5], ["#1565c0", 2, 2]], "m/s", []);
    plot($("plot-gap"), [["#c62828", 3, 2]], "m", [[0, "#b71c1c", "contact"]]);
    const last = hist[hist.length - 1];
    setText($("plot-speed-text"), last && last[2] !== null
      ? `now: mean ${last[1].toFixed(2)}, fastest ${last[2].toFixed(2)} m/s` : "no speeds yet");
    setText($("plot-gap-text"), last && last[3] !== null
      ? `now: ${last[3].toFixed(2)} m (R${last[4][0]}-R${last[4][1]})` : "fewer than two robots");
  }

  return { add, draw, minGap };
})();
