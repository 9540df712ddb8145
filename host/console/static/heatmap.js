// The Scanner page's localisation window: the layout with tile names along the grid,
// every scanned tile coloured by the chosen level's temperature on ONE colour scale shared
// by every level (default 14..34 °C, the operator sets min/max or fits it to the data), a
// perceptually uniform colour map (viridis, shipped here as data), the ASHRAE bands on
// the legend, rack inlets outside the bands outlined, a hover read-out per tile, the cart
// (measured) and the cart's ground truth (simulation). Every cart of the console at once:
// each in its own colour with its robot id, the tiles all of them scanned merged (a
// tile's latest sample, whoever took it; the hover names the carts), a silent cart grey.
"use strict";

const Heatmap = (() => {
  // viridis (matplotlib's), 32 stops; linear in between
  const VIRIDIS = ["440154", "470d60", "48186a", "482374", "472e7c", "453882", "424186", "3e4a89",
    "3a548c", "365d8d", "32658e", "2e6d8e", "2b758e", "287d8e", "25848e", "228c8d", "1f948c",
    "1e9c89", "20a386", "25ab82", "2eb37c", "3aba76", "48c16e", "58c765", "6ccd5a", "7fd34e",
    "93d741", "a8db34", "c0df25", "d5e21a", "eae51a", "fde725"].map((h) =>
    [0, 2, 4].map((i) => parseInt(h.slice(i, i + 2), 16)));
  // ASHRAE TC 9.9 for IT inlet air (host/rmmt/report.py uses the same figures)
  const RECOMMENDED = [18, 27], ALLOWABLE = [15, 32];
  const DEFAULT_SCALE = [14, 34];
  // the cart's centre along the robot's heading (rmmt_daq's default --cart-offset): the
  // simulator's ground truth is the robot's; the cart is towed behind it
  const CART_OFFSET_M = -0.75;
  const KIND = { ".": "floor", "@": "floor", ":": "perf", "C": "crac", "X": "column", "#": "wall",
                 "^": "rack", "v": "rack", ">": "rack", "<": "rack" };
  const FACE = { "^": [0, 1], "v": [0, -1], ">": [1, 0], "<": [-1, 0] };
  const FILL = { floor: "#f5f5f5", perf: "#e3f2fd", crac: "#5d4037", column: "#212121",
                 wall: "#455a64", rack: "#9e9e9e" };
  const M = { left: 30, top: 18, bottom: 18, right: 4 };     // margins for the tile names

  const scale = { lo: DEFAULT_SCALE[0], hi: DEFAULT_SCALE[1] };
  const stats = window.heatmapStats = { draws: 0, outlined: [], cartTruth: null, scale, hover: null };
  let geo = null, cur = null, lastLists = null;   // last geometry, the tiles' current samples, every cart's samples

  function colour(t) {              // 0..1 -> "rgb()"
    t = Math.max(0, Math.min(1, t)) * (VIRIDIS.length - 1);
    const i = Math.min(VIRIDIS.length - 2, Math.floor(t)), f = t - i;
    const c = [0, 1, 2].map((k) => Math.round(VIRIDIS[i][k] + f * (VIRIDIS[i + 1][k] - VIRIDIS[i][k])));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }
  const valueColour = (v) => colour((v - scale.lo) / (scale.hi - scale.lo));

  function columnLetters(x) {       // 0 -> A, 25 -> Z, 26 -> AA (mrobot_common.layout.tile_name)
    let s = ""; x += 1;
    while (x) { const r = (x - 1) % 26; s = String.fromCharCode(65 + r) + s; x = Math.floor((x - 1) / 26); }
    return s;
  }
  const tileName = (x, y) => columnLetters(x) + String(y + 1);

  function geometry(cv, layout, samples) {
    let nx = layout ? layout.nx : 10, ny = layout ? layout.ny : 10;
    for (const s of samples) { nx = Math.max(nx, s.tile[0] + 1); ny = Math.max(ny, s.tile[1] + 1); }
    const tp = Math.max(4, Math.floor(Math.min((cv.width - M.left - M.right) / nx,
                                               (cv.height - M.top - M.bottom) / ny)));
    return { nx, ny, tp, tile_m: layout ? layout.tile_m : 0.6096,
             X: (x) => M.left + x * tp, Y: (y) => M.top + (ny - y) * tp };   // tile coords -> px (y up)
  }

  function classify(v) {
    if (v > ALLOWABLE[1] || v < ALLOWABLE[0]) return "allowable";
    if (v > RECOMMENDED[1] || v < RECOMMENDED[0]) return "recommended";
    return null;
  }

  function drawLayout(g, G, L) {
    const tp = G.tp;
    for (let i = 0; i < L.ny; i++) {
      const row = L.rows[i], y = L.ny - 1 - i;
      for (let x = 0; x < L.nx; x++) {
        const ch = row[x], kind = KIND[ch] || "floor", px = G.X(x), py = G.Y(y + 1);
        g.fillStyle = FILL[kind]; g.fillRect(px, py, tp, tp);
        g.strokeStyle = "#cfd8dc"; g.lineWidth = 0.5; g.strokeRect(px, py, tp, tp);
        if (kind === "crac" || kind === "column") {     // not a temperature: a letter
          g.fillStyle = "#fff"; g.font = `${Math.round(tp * 0.45)}px DejaVu Sans, sans-serif`;
          g.textAlign = "center"; g.textBaseline = "middle";
          g.fillText(kind === "crac" ? "C" : "X", px + tp / 2, py + tp / 2);
        }
        if (kind === "rack") {                           // the front (inlet) face in blue
          const [fx, fy] = FACE[ch];
          g.strokeStyle = "#1565c0"; g.lineWidth = 3; g.beginPath();
          if (fx !== 0) { const ex = px + (fx > 0 ? tp - 1.5 : 1.5); g.moveTo(ex, py); g.lineTo(ex, py + tp); }
          else { const ey = py + (fy > 0 ? 1.5 : tp - 1.5); g.moveTo(px, ey); g.lineTo(px + tp, ey); }
          g.stroke();
        } else if (kind === "perf") {
          g.fillStyle = "#64b5f6";
          for (const [a, b] of [[0.3, 0.3], [0.7, 0.3], [0.3, 0.7], [0.7, 0.7]])
            g.fillRect(px + a * tp - 1.5, py + b * tp - 1.5, 3, 3);
        }
      }
    }
  }

  function drawNames(g, G) {         // column letters above and below, row numbers at the left
    const step = G.tp >= 18 ? 1 : G.tp >= 9 ? 2 : 5;
    g.fillStyle = "#37474f"; g.font = "11px DejaVu Sans, sans-serif"; g.textBaseline = "middle";
    g.textAlign = "center";
    const names = { cols: [], rows: [] };
    for (let x = 0; x < G.nx; x += step) {
      const cx = G.X(x) + G.tp / 2, name = columnLetters(x);
      g.fillText(name, cx, M.top / 2); g.fillText(name, cx, G.Y(0) + M.bottom / 2);
      names.cols.push(name);
    }
    g.textAlign = "right";
    for (let y = 0; y < G.ny; y += step) {
      g.fillText(String(y + 1), M.left - 4, G.Y(y) - G.tp / 2);
      names.rows.push(String(y + 1));
    }
    stats.names = names;
  }

  function drawTiles(g, G, level) {
    const tp = G.tp;
    for (const s of cur.values()) {
      const v = s.levels[level], px = G.X(s.tile[0]), py = G.Y(s.tile[1] + 1);
      g.fillStyle = v === null ? "#bdbdbd" : valueColour(v);
      g.fillRect(px + 1, py + 1, tp - 2, tp - 2);
      if (v === null) {              // no valid sensor at this height: hatched
        g.strokeStyle = "#757575"; g.lineWidth = 1; g.beginPath();
        g.moveTo(px + 2, py + tp - 2); g.lineTo(px + tp - 2, py + 2); g.stroke();
      }
    }
  }

  function drawInlets(g, G, L, level) {   // rack inlets outside the ASHRAE bands, outlined
    stats.outlined = [];
    if (!L || !L.racks) return;
    const tp = G.tp, seen = new Set();
    for (const r of L.racks) {
      const key = r.front.join(",");
      if (seen.has(key)) continue;
      seen.add(key);
      const s = cur.get(key), v = s ? s.levels[level] : null;
      const c = v === null || v === undefined ? null : classify(v);
      if (!c) continue;
      const px = G.X(r.front[0]), py = G.Y(r.front[1] + 1);
      g.strokeStyle = "#d50000"; g.lineWidth = c === "allowable" ? 4 : 2.5;
      g.setLineDash(c === "allowable" ? [] : [5, 3]);
      g.strokeRect(px + 2, py + 2, tp - 4, tp - 4); g.setLineDash([]);
      stats.outlined.push({ tile: tileName(r.front[0], r.front[1]), value: v, band: c });
    }
  }

  function cross(g, x, y, colour, w) {
    g.strokeStyle = colour; g.lineWidth = w; g.beginPath();
    g.moveTo(x - 6, y - 6); g.lineTo(x + 6, y + 6); g.moveTo(x - 6, y + 6); g.lineTo(x + 6, y - 6);
    g.stroke(); g.lineWidth = 1;
  }

  // every cart's colour and label by its robot id (the same on the map and in its panel)
  const CART_COLOURS = ["#1565c0", "#d81b60", "#ef6c00", "#6a1b9a", "#00838f", "#827717",
                        "#4e342e", "#283593"];
  const STALE = "#9e9e9e";
  const cartColour = (id) => CART_COLOURS[((id % CART_COLOURS.length) + CART_COLOURS.length) % CART_COLOURS.length];

  // where a cart is drawn: its measured floor pose, else its registered tile's centre
  // and heading (metres, radians)
  function cartPose(s, tile_m) {
    if (s.pose_known && s.cart[0] !== null && s.cart[1] !== null && s.cart[2] !== null)
      return [s.cart[0], s.cart[1], s.cart[2]];
    return [(s.tile[0] + 0.5) * tile_m, (s.tile[1] + 0.5) * tile_m, s.heading_deg * Math.PI / 180];
  }

  function drawLabel(g, x, y, text, colour) {
    g.font = "bold 12px DejaVu Sans, sans-serif"; g.textAlign = "left"; g.textBaseline = "middle";
    const w = g.measureText(text).width;
    g.fillStyle = "rgba(255,255,255,0.9)"; g.fillRect(x - 2, y - 8, w + 4, 16);
    g.strokeStyle = colour; g.lineWidth = 1.5; g.strokeRect(x - 2, y - 8, w + 4, 16);
    g.fillStyle = colour; g.fillText(text, x, y);
  }

  // what the map shows of one cart {cart (its snapshot entry), stale, label}: drawCart
  // reads only this, so the page redraws the map only when it changes (cartsKey)
  function cartView(e) {
    const c = e.cart, s = c.status;
    return { id: c.id, stale: e.stale, label: e.label,
             status: s ? { tile: s.tile, blocked: s.blocked, pose_known: s.pose_known, cart: s.cart,
                           heading_deg: s.heading_deg } : null,
             obstacles: c.autoscan ? c.autoscan.obstacles : [], truth: c.truth };
  }
  const cartsKey = (carts) => JSON.stringify(carts.map(cartView));

  // one cart (cartView); returns what was drawn
  function drawCart(g, G, v) {
    const s = v.status, tp = G.tp;
    const col = v.stale ? STALE : cartColour(v.id);
    const out = { id: v.id, colour: col, stale: v.stale, tile: null, heading_deg: null, truth: null };
    if (s) {
      g.strokeStyle = col; g.lineWidth = 3;                 // registered tile
      g.setLineDash(v.stale ? [4, 3] : []);
      g.strokeRect(G.X(s.tile[0]) + 1.5, G.Y(s.tile[1] + 1) + 1.5, tp - 3, tp - 3);
      g.setLineDash([]);
      const obs = [];
      if (s.blocked) obs.push(s.blocked);
      obs.push(...v.obstacles);
      for (const [x, y] of obs) cross(g, G.X(x) + tp / 2, G.Y(y + 1) + tp / 2, "#c62828", 3);
      const [mx, my, th] = cartPose(s, G.tile_m);
      const x = G.X(mx / G.tile_m), y = G.Y(my / G.tile_m);
      g.save(); g.translate(x, y); g.rotate(-th);            // the cart, its heading
      g.globalAlpha = 0.9;
      g.fillStyle = col; g.fillRect(-0.3 * tp, -0.3 * tp, 0.6 * tp, 0.6 * tp);
      g.globalAlpha = 1;
      g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath(); g.moveTo(0, 0); g.lineTo(0.45 * tp, 0); g.stroke();
      g.restore();
      drawLabel(g, x + 0.35 * tp, y - 0.35 * tp, v.label, col);
      out.tile = [Math.floor(mx / G.tile_m), Math.floor(my / G.tile_m)];
      out.heading_deg = Math.round(th * 180 / Math.PI);
      out.at = [x, y];
    }
    if (v.truth && v.truth[0] !== null) {       // the cart's ground truth: behind the robot
      const [rx, ry, th] = v.truth;
      const x = rx + CART_OFFSET_M * Math.cos(th), y = ry + CART_OFFSET_M * Math.sin(th);
      out.truth = [x, y];
      g.setLineDash([]); cross(g, G.X(x / G.tile_m), G.Y(y / G.tile_m), "#fff", 5);
      cross(g, G.X(x / G.tile_m), G.Y(y / G.tile_m), "#2e7d32", 2.5);
    }
    return out;
  }

  // the layout and the tile names: drawn once per layout and geometry, then copied
  let base = null;
  function baseLayer(cv, G, layout) {
    const key = `${cv.width}x${cv.height}:${G.nx}x${G.ny}:${G.tp}`;
    if (!base || base.key !== key || base.layout !== layout) {
      const off = document.createElement("canvas");
      off.width = cv.width; off.height = cv.height;
      const g = off.getContext("2d");
      if (layout) drawLayout(g, G, layout);
      else { g.fillStyle = FILL.floor; g.fillRect(G.X(0), G.Y(G.ny), G.nx * G.tp, G.ny * G.tp); }
      drawNames(g, G);
      base = { key, layout, canvas: off };
    }
    return base.canvas;
  }

  // a tile's current value: the latest sample of any cart (each sample gets its cart's id
  // and its tile's key once)
  function merge(lists) {
    const m = new Map();
    for (const [rid, list] of Object.entries(lists)) {
      const r = Number(rid);
      for (const s of list) {
        if (s.key === undefined) { s.key = s.tile.join(","); s.robot = r; }
        const o = m.get(s.key);
        if (!o || s.utime >= o.utime) m.set(s.key, s);
      }
    }
    return m;
  }

  // the carts that scanned tile (x, y) other than ``but`` (for the hover only)
  function scannedBy(x, y, but) {
    const k = `${x},${y}`, out = [];
    for (const [rid, list] of Object.entries(lastLists || {}))
      if (Number(rid) !== but && list.some((s) => s.key === k)) out.push("R" + rid);
    return out;
  }

  // the whole window: layout (may be null), each cart's samples in order ({robot: [...]}),
  // level index, the carts to draw ([{cart, stale, label}]) and the selected cart's id
  function draw(cv, layout, lists, level, carts, selected) {
    const g = cv.getContext("2d");
    g.clearRect(0, 0, cv.width, cv.height);
    cur = merge(lists);
    lastLists = lists;
    const G = geo = geometry(cv, layout, cur.values());
    g.drawImage(baseLayer(cv, G, layout), 0, 0);
    drawTiles(g, G, level);
    drawInlets(g, G, layout, level);
    // the selected cart last (on top)
    const order = [...carts].sort((a, b) => (a.cart.id === selected) - (b.cart.id === selected));
    stats.carts = order.map((e) => drawCart(g, G, cartView(e))).sort((a, b) => a.id - b.id);
    const sel = stats.carts.find((d) => d.id === selected) || stats.carts[0];
    stats.cartTruth = sel ? sel.truth : null;
    stats.draws++;
    stats.geometry = { left: M.left, top: M.top, tp: G.tp, nx: G.nx, ny: G.ny };
  }

  // ---- the legend's colour bar: ticks, ASHRAE bands ----------------------------------
  function niceStep(span) {
    for (const s of [0.5, 1, 2, 5, 10, 20]) if (span / s <= 8) return s;
    return 50;
  }

  function drawScale(cv) {
    const g = cv.getContext("2d"), W = cv.width, pad = 14, bw = W - 2 * pad;
    const X = (v) => pad + (v - scale.lo) / (scale.hi - scale.lo) * bw;
    g.clearRect(0, 0, W, cv.height);
    for (let i = 0; i < bw; i++) { g.fillStyle = colour(i / (bw - 1)); g.fillRect(pad + i, 30, 1, 14); }
    g.strokeStyle = "#90a4ae"; g.strokeRect(pad - 0.5, 29.5, bw + 1, 15);
    g.font = "10px DejaVu Sans, sans-serif"; g.textBaseline = "top";
    const bands = [["allowable A1", ALLOWABLE, "#ef6c00", 2], ["recommended", RECOMMENDED, "#2e7d32", 15]];
    const ticks = [];
    for (const [name, [a, b], col, y] of bands) {           // a bracket above the bar
      const xa = Math.max(pad, X(a)), xb = Math.min(pad + bw, X(b));
      if (xb <= xa) continue;
      g.strokeStyle = col; g.lineWidth = 2; g.beginPath();
      g.moveTo(xa, y + 11); g.lineTo(xa, y + 6); g.lineTo(xb, y + 6); g.lineTo(xb, y + 11); g.stroke();
      g.fillStyle = col; g.textAlign = "center";
      const label = `${name} ${a}–${b}`;
      g.fillStyle = "#fff"; const tw = g.measureText(label).width;
      g.fillRect((xa + xb) / 2 - tw / 2 - 2, y, tw + 4, 11);
      g.fillStyle = col; g.fillText(label, (xa + xb) / 2, y);
      for (const v of [a, b]) if (v >= scale.lo && v <= scale.hi) ticks.push([v, col]);
    }
    const step = niceStep(scale.hi - scale.lo);
    for (let v = Math.ceil(scale.lo / step) * step; v <= scale.hi + 1e-9; v += step)
      if (!ticks.some(([t]) => Math.abs(X(t) - X(v)) < 14)) ticks.push([v, "#37474f"]);
    g.lineWidth = 1; g.textAlign = "center";
    for (const [v, col] of ticks) {
      const x = X(v);
      g.strokeStyle = col; g.beginPath(); g.moveTo(x, 29); g.lineTo(x, 48); g.stroke();
      g.fillStyle = col; g.fillText(String(Number(v.toFixed(1))), x, 49);
    }
    stats.ticks = ticks.map(([v]) => v).sort((a, b) => a - b);
    stats.bands = { recommended: RECOMMENDED, allowable: ALLOWABLE };
  }

  // the operator's scale: numbers typed, or fitted to every level of every tile scanned
  function setScale(lo, hi) {
    if (!isFinite(lo) || !isFinite(hi) || hi - lo < 0.5) return false;
    scale.lo = lo; scale.hi = hi;
    return true;
  }
  function fit(lists) {             // {robot: [sample]}: every cart's
    let lo = Infinity, hi = -Infinity;
    for (const list of Object.values(lists))
      for (const s of list) for (const v of s.levels) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!isFinite(lo)) return false;
    lo = Math.floor(lo); hi = Math.max(Math.ceil(hi), lo + 2);
    return setScale(lo, hi);
  }

  // ---- hover ----------------------------------------------------------------------------
  function tileAt(px, py) {
    if (!geo) return null;
    const x = Math.floor((px - M.left) / geo.tp), y = geo.ny - 1 - Math.floor((py - M.top) / geo.tp);
    return x >= 0 && y >= 0 && x < geo.nx && y < geo.ny ? [x, y] : null;
  }

  function describe(x, y, layout, level, levelName) {
    let kind = "floor";
    if (layout && y < layout.ny && x < layout.nx) kind = KIND[layout.rows[layout.ny - 1 - y][x]] || "floor";
    const kindText = { floor: "floor", perf: "perforated tile", crac: "CRAC unit", column: "column",
                       wall: "wall", rack: "rack" }[kind];
    const head = `${tileName(x, y)} (${x}, ${y}) ${kindText}`;
    const s = cur && cur.get(`${x},${y}`);
    if (!s) return kind === "floor" || kind === "perf" ? `${head}: not scanned` : head;
    const v = s.levels[level];
    const when = new Date(s.utime / 1000).toLocaleTimeString("en-GB");
    const val = v === null ? `no valid sensor at ${levelName}` : `${v.toFixed(2)} °C at ${levelName}`;
    const band = v === null ? "" : classify(v) ? ` (outside ${classify(v)})` : "";
    const others = scannedBy(x, y, s.robot);
    return `${head}: ${val}${band}; scanned by R${s.robot}${others.length ? " (also " + others.join(", ") + ")" : ""}; ` +
           `sample at ${when}, heading ${s.heading_deg}°; sensors ${s.valid}/72 valid`;
  }

  return { draw, cartsKey, drawScale, setScale, fit, tileAt, describe, tileName, colour, scale, cartColour, STALE,
           RECOMMENDED, ALLOWABLE, DEFAULT_SCALE };
})();
