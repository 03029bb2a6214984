// swarmd operator console: vanilla JavaScript on a canvas, no libraries.
//
// Data comes from the console server: GET /api/config once, then Server-Sent Events on
// /api/stream ("hello" with the trails, "state" every tick, "book", "coverage", "targets"
// when they change). Actions are JSON POSTs; the server validates every one.
//
// Coordinates: the workspace is [0, L1] x [0, L2] in workspace units, y up. The draft's
// shaded cells live on the daemons' raster (config.grid, w x h cells), so a shaded cell is
// exactly one commanded cell in every daemon's target.
"use strict";

(() => {
  const $ = (selector) => document.querySelector(selector);
  const MAX_DRAFT_CELLS = 4000; // 16 bytes a point: keeps one command under 64 KiB
  const TRAIL_POINTS = 600;
  const TRAIL_STEP = 0.004;
  // Trails show the last minute only, fading with age: since-the-start trails make a tangle
  // that buries the labels.
  const TRAIL_SECONDS = 60;
  const TRAIL_BANDS = 8;
  const nowS = () => performance.now() / 1000;
  const DOUBLE_TAP_MS = 380;
  const DOUBLE_TAP_PX = 28;
  const TAP_MOVE_PX = 10;

  // Perceptual colour maps (matplotlib's plasma and inferno, 10 stops each).
  const PLASMA = ["#0d0887", "#46039f", "#7201a8", "#9c179e", "#bd3786", "#d8576b", "#ed7953", "#fb9f3a", "#fdca26", "#f0f921"];
  const INFERNO = ["#000004", "#1b0c41", "#4a0c6b", "#781c6d", "#a52c60", "#cf4446", "#ed6925", "#fb9b06", "#f7d13d", "#fcffa4"];

  function lut(stops) {
    const rgb = stops.map((h) => [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16)));
    const out = new Uint8ClampedArray(256 * 3);
    for (let v = 0; v < 256; v++) {
      const t = (v / 255) * (rgb.length - 1);
      const i = Math.min(rgb.length - 2, Math.floor(t));
      const f = t - i;
      for (let c = 0; c < 3; c++) out[v * 3 + c] = rgb[i][c] * (1 - f) + rgb[i + 1][c] * f;
    }
    return out;
  }
  const LUTS = { target: lut(PLASMA), preview: lut(PLASMA), coverage: lut(INFERNO) };

  const S = {
    config: null,
    state: null,
    book: { version: 0, events: [], commands: [], zones: [] },
    coverage: null,
    targets: {},
    trails: new Map(),
    tool: "view",
    layer: "target",
    role: "explorer",
    brush: 3,
    weight: 1,
    draft: { cells: new Set(), polygons: [], open: [] },
    undo: [],
    preview: null,
    previewStale: false,
    live: false,
    lastMessage: 0,
    view: { s: 1, ox: 0, oy: 0, w: 0, h: 0, dpr: 1 },
    pointer: null,
    lastTap: null,
    hover: null,
    images: {},
    background: null,
    dirty: true,
  };

  const canvas = $("#map");
  const ctx = canvas.getContext("2d");

  // -- small helpers -------------------------------------------------------------------------

  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (k === "class") node.className = v;
      else if (k === "text") node.textContent = v;
      else if (k === "style") Object.assign(node.style, v); // CSSOM: allowed by the page's CSP
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else if (v !== undefined && v !== null) node.setAttribute(k, v);
    }
    for (const child of children) if (child !== null && child !== undefined) node.append(child);
    return node;
  }

  function fmt(v, digits = 2) {
    return typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "–";
  }

  function fmtMetric(v) {
    if (typeof v !== "number" || !isFinite(v)) return "–";
    return v >= 0.01 ? v.toFixed(3) : v.toExponential(2);
  }

  function ago(t) {
    const s = Math.max(0, Date.now() / 1000 - t);
    if (s < 60) return `${s.toFixed(0)} s ago`;
    if (s < 3600) return `${(s / 60).toFixed(0)} min ago`;
    return `${(s / 3600).toFixed(1)} h ago`;
  }

  let toastTimer = 0;
  function toast(text, error = false) {
    const node = $("#toast");
    node.textContent = text;
    node.classList.toggle("error", error);
    node.classList.add("show");
    clearTimeout(toastTimer);
    toastTimer = setTimeout(() => node.classList.remove("show"), error ? 6000 : 3500);
  }

  async function post(path, body) {
    let response;
    try {
      response = await fetch(path, {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify(body),
      });
    } catch (err) {
      throw new Error(`the console server is unreachable (${err.message})`);
    }
    let data = {};
    try {
      data = await response.json();
    } catch (err) {
      data = { error: `HTTP ${response.status}` };
    }
    if (!response.ok) throw new Error(data.error || `HTTP ${response.status}`);
    return data;
  }

  function lengths() {
    return S.config ? S.config.workspace.lengths : [1, 1];
  }

  // -- geometry ------------------------------------------------------------------------------

  function layout() {
    const rect = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(rect.width));
    const h = Math.max(1, Math.round(rect.height));
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    const [l1, l2] = lengths();
    // Keep the workspace clear of the overlays: the toolbar on the left, the hint and the
    // legend on top, the draft bar (when shown) at the bottom.
    const box = (selector) => {
      const node = $(selector);
      return node.classList.contains("hidden") ? null : node.getBoundingClientRect();
    };
    const toolbar = box("#toolbar");
    const side = toolbar && toolbar.height > toolbar.width; // a column on the left, or a row on top
    const tops = [box("#hint"), box("#legend"), side ? null : toolbar].filter(Boolean);
    const overTop = tops.map((r) => r.bottom - rect.top);
    const dock = box("#draftbar");
    const dockHeight = dock ? rect.bottom - dock.top : 0;
    $("#stage").style.setProperty("--dock", `${dockHeight}px`);
    const margin = {
      left: (side ? toolbar.right - rect.left : 0) + 40,
      right: 24,
      top: Math.max(24, ...overTop) + 16,
      bottom: dockHeight + 34,
    };
    const availW = Math.max(50, w - margin.left - margin.right);
    const availH = Math.max(50, h - margin.top - margin.bottom);
    const s = Math.min(availW / l1, availH / l2);
    S.view = {
      s,
      ox: margin.left + (availW - l1 * s) / 2,
      oy: margin.top + (availH - l2 * s) / 2,
      w,
      h,
      dpr,
    };
  }

  function toScreen(x, y) {
    const v = S.view;
    return [v.ox + x * v.s, v.oy + (lengths()[1] - y) * v.s];
  }

  function toWorld(px, py) {
    const v = S.view;
    return [(px - v.ox) / v.s, lengths()[1] - (py - v.oy) / v.s];
  }

  function inside([x, y]) {
    const [l1, l2] = lengths();
    return x >= 0 && y >= 0 && x <= l1 && y <= l2;
  }

  function eventPoint(e) {
    const rect = canvas.getBoundingClientRect();
    return [e.clientX - rect.left, e.clientY - rect.top];
  }

  function cellOf([x, y]) {
    const { w, h } = S.config.grid;
    const [l1, l2] = lengths();
    return [Math.floor((x / l1) * w), Math.floor((y / l2) * h)];
  }

  function cellCentre(index) {
    const { w, h } = S.config.grid;
    const [l1, l2] = lengths();
    const i = index % w;
    const j = Math.floor(index / w);
    return [((i + 0.5) * l1) / w, ((j + 0.5) * l2) / h];
  }

  function pointInPolygon([x, y], polygon) {
    let inside = false;
    for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i++) {
      const [xi, yi] = polygon[i];
      const [xj, yj] = polygon[j];
      if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
    }
    return inside;
  }

  // -- heat grids ----------------------------------------------------------------------------

  function decodeGrid(grid) {
    if (!grid || !grid.data) return null;
    const raw = atob(grid.data);
    const bytes = new Uint8Array(raw.length);
    for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
    return { w: grid.w, h: grid.h, max: grid.max, bytes };
  }

  function gridImage(grid, kind) {
    // An offscreen canvas of w x h pixels, row 0 at the top (y = L2).
    if (!grid) return null;
    const table = LUTS[kind];
    const off = document.createElement("canvas");
    off.width = grid.w;
    off.height = grid.h;
    const octx = off.getContext("2d");
    const image = octx.createImageData(grid.w, grid.h);
    for (let j = 0; j < grid.h; j++) {
      const row = grid.h - 1 - j;
      for (let i = 0; i < grid.w; i++) {
        const v = grid.bytes[j * grid.w + i];
        const o = (row * grid.w + i) * 4;
        image.data[o] = table[v * 3];
        image.data[o + 1] = table[v * 3 + 1];
        image.data[o + 2] = table[v * 3 + 2];
        // over a background image the low end fades out, so the picture shows through
        image.data[o + 3] = S.background ? 60 + (195 * v) / 255 : 255;
      }
    }
    octx.putImageData(image, 0, 0);
    return off;
  }

  function refreshImages() {
    S.images.target = gridImage(S.targets[S.role] || null, "target");
    S.images.coverage = gridImage(S.coverage, "coverage");
    S.images.preview = gridImage(S.preview, "preview");
    drawMinimap("#mini-target", S.images.target);
    drawMinimap("#mini-coverage", S.images.coverage);
    updateLegend();
    S.dirty = true;
  }

  function drawMinimap(selector, image) {
    const mini = $(selector);
    const mctx = mini.getContext("2d");
    const [l1, l2] = lengths();
    mctx.fillStyle = "#070b11";
    mctx.fillRect(0, 0, mini.width, mini.height);
    if (!image) {
      mctx.fillStyle = "#4a5d73";
      mctx.font = "13px DejaVu Sans, sans-serif";
      mctx.textAlign = "center";
      mctx.fillText("no data yet", mini.width / 2, mini.height / 2);
      return;
    }
    const s = Math.min(mini.width / l1, mini.height / l2);
    const ox = (mini.width - l1 * s) / 2;
    const oy = (mini.height - l2 * s) / 2;
    mctx.imageSmoothingEnabled = true;
    mctx.drawImage(image, ox, oy, l1 * s, l2 * s);
    // the agents, as dots, so the two maps read at a glance
    for (const a of agentsList()) {
      if (typeof a.x !== "number") continue;
      mctx.fillStyle = a.color;
      mctx.beginPath();
      mctx.arc(ox + a.x * s, oy + (l2 - a.y) * s, 3.2, 0, 2 * Math.PI);
      mctx.fill();
    }
  }

  function updateLegend() {
    const legend = $("#legend");
    const layer = S.layer;
    legend.classList.toggle("hidden", layer === "off");
    legend.classList.toggle("coverage", layer === "coverage");
    let title = "";
    let max = null;
    if (layer === "target") {
      title = `Target φ · ${S.role}`;
      max = S.targets[S.role] && S.targets[S.role].max;
    } else if (layer === "coverage") {
      const c = S.coverage;
      title = c ? `Coverage c_k · ${c.agents} agents` : "Coverage c_k · waiting";
      max = c && c.max;
    } else if (layer === "preview") {
      title = S.previewStale ? "Preview (outdated: draft changed)" : `Preview · ${S.role}`;
      max = S.preview && S.preview.max;
    }
    $("#legend-title").textContent = title;
    $("#legend-max").textContent = max ? `${fmt(max, 2)} /unit²` : "high";
  }

  // -- drawing -------------------------------------------------------------------------------

  function draw() {
    S.dirty = false;
    layout();
    const { dpr, w, h, s } = S.view;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    ctx.fillStyle = "#070b11";
    ctx.fillRect(0, 0, w, h);
    if (!S.config) return;
    const [l1, l2] = lengths();
    const [x0, y0] = toScreen(0, l2);
    const ww = l1 * s;
    const hh = l2 * s;

    // workspace
    ctx.fillStyle = "#0d1520";
    ctx.fillRect(x0, y0, ww, hh);
    if (S.background && S.background.complete && S.background.naturalWidth) {
      ctx.globalAlpha = 0.9;
      ctx.drawImage(S.background, x0, y0, ww, hh);
      ctx.globalAlpha = 1;
    }
    const image = S.layer === "off" ? null : S.images[S.layer];
    if (image) {
      ctx.save();
      ctx.globalAlpha = S.background ? 0.8 : 0.9;
      ctx.imageSmoothingEnabled = true;
      ctx.imageSmoothingQuality = "high";
      ctx.drawImage(image, x0, y0, ww, hh);
      ctx.restore();
    }
    drawGrid(x0, y0, ww, hh);
    S.labels = [];
    drawOutline();
    drawZones();
    drawCommands();
    ctx.save();
    ctx.beginPath();
    ctx.rect(x0, y0, ww, hh);
    ctx.clip();
    drawTrails();
    drawEventAreas(); // an event's circle ends at the workspace's edge
    ctx.restore();
    drawEvents();
    drawAgents();
    drawDraft();
    drawHover();
    // Names last, above every trail, marker and region.
    const labels = S.labels;
    S.labels = null;
    for (const [text, x, y, color] of labels) label(text, x, y, color);
  }

  function niceStep(span, target) {
    const raw = span / target;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }

  function drawGrid(x0, y0, ww, hh) {
    const [l1, l2] = lengths();
    const ws = S.config.workspace;
    const metres = ws.width_m ? ws.width_m / l1 : null; // metres per unit
    const span = metres ? Math.max(l1, l2) * metres : Math.max(l1, l2);
    const step = niceStep(span, 8) / (metres || 1);
    ctx.save();
    ctx.lineWidth = 1;
    ctx.strokeStyle = "rgba(160, 190, 220, 0.13)";
    ctx.fillStyle = "#8aa0b8";
    ctx.font = "11px DejaVu Sans, sans-serif";
    ctx.beginPath();
    for (let x = 0; x <= l1 + 1e-9; x += step) {
      const [sx] = toScreen(x, 0);
      ctx.moveTo(Math.round(sx) + 0.5, y0);
      ctx.lineTo(Math.round(sx) + 0.5, y0 + hh);
    }
    for (let y = 0; y <= l2 + 1e-9; y += step) {
      const [, sy] = toScreen(0, y);
      ctx.moveTo(x0, Math.round(sy) + 0.5);
      ctx.lineTo(x0 + ww, Math.round(sy) + 0.5);
    }
    ctx.stroke();
    const label = (v) => (metres ? `${+(v * metres).toFixed(1)} m` : `${+v.toFixed(2)}`);
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    for (let x = 0; x <= l1 + 1e-9; x += step) ctx.fillText(label(x), toScreen(x, 0)[0], y0 + hh + 6);
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (let y = 0; y <= l2 + 1e-9; y += step) ctx.fillText(label(y), x0 - 6, toScreen(0, y)[1]);
    ctx.strokeStyle = "rgba(160, 190, 220, 0.55)";
    ctx.lineWidth = 1.5;
    ctx.strokeRect(x0, y0, ww, hh);
    ctx.restore();
  }

  function drawOutline() {
    const lines = S.config.outline;
    if (!lines) return;
    ctx.save();
    ctx.strokeStyle = "#e2e8f0";
    ctx.lineWidth = 2;
    ctx.setLineDash([7, 4]);
    for (const line of lines) {
      ctx.beginPath();
      line.forEach(([x, y], i) => {
        const [sx, sy] = toScreen(x, y);
        if (i === 0) ctx.moveTo(sx, sy);
        else ctx.lineTo(sx, sy);
      });
      ctx.stroke();
    }
    ctx.restore();
  }

  function polygonPath(points) {
    ctx.beginPath();
    points.forEach(([x, y], i) => {
      const [sx, sy] = toScreen(x, y);
      if (i === 0) ctx.moveTo(sx, sy);
      else ctx.lineTo(sx, sy);
    });
    ctx.closePath();
  }

  function cellIndices(points) {
    const { w } = S.config.grid;
    const out = new Set();
    for (const p of points) {
      const [i, j] = cellOf(p);
      out.add(j * w + i);
    }
    return out;
  }

  function drawCells(cells, color, alpha, outline = true) {
    // Fill the cells (indices j * w + i) and stroke the boundary of their union.
    const { w, h } = S.config.grid;
    const [l1, l2] = lengths();
    const cw = (l1 / w) * S.view.s;
    const ch = (l2 / h) * S.view.s;
    const corner = (i, j) => toScreen((i * l1) / w, (j * l2) / h);
    ctx.save();
    ctx.fillStyle = color;
    ctx.globalAlpha = alpha;
    for (const index of cells) {
      const [sx, sy] = corner(index % w, Math.floor(index / w) + 1);
      ctx.fillRect(sx, sy, cw + 0.6, ch + 0.6);
    }
    if (outline) {
      ctx.globalAlpha = 1;
      ctx.strokeStyle = color;
      ctx.lineWidth = 2;
      ctx.beginPath();
      const edge = (a, b) => {
        ctx.moveTo(...a);
        ctx.lineTo(...b);
      };
      for (const index of cells) {
        const i = index % w;
        const j = Math.floor(index / w);
        if (i === 0 || !cells.has(index - 1)) edge(corner(i, j), corner(i, j + 1));
        if (i === w - 1 || !cells.has(index + 1)) edge(corner(i + 1, j), corner(i + 1, j + 1));
        if (j === 0 || !cells.has(index - w)) edge(corner(i, j), corner(i + 1, j));
        if (j === h - 1 || !cells.has(index + w)) edge(corner(i, j + 1), corner(i + 1, j + 1));
      }
      ctx.stroke();
    }
    ctx.restore();
  }

  function drawZones() {
    // No-go zones: robots keep out (zero target, planner, autopilot fence).
    for (const zone of S.book.zones || []) {
      ctx.save();
      polygonPath(zone.polygon);
      ctx.fillStyle = "#f43f5e";
      ctx.globalAlpha = 0.22;
      ctx.fill();
      ctx.globalAlpha = 0.95;
      ctx.strokeStyle = "#f43f5e";
      ctx.setLineDash([6, 4]);
      ctx.lineWidth = 2;
      ctx.stroke();
      ctx.restore();
      const [x, y] = toScreen(...zone.polygon[0]);
      if (S.labels) S.labels.push([`no-go ${zone.id}`, x + 6, y - 6, "#f43f5e"]);
    }
  }

  function drawCommands() {
    for (const command of S.book.commands) {
      if (command.action !== "set") continue;
      for (const region of command.regions) {
        if (region.points) drawCells(cellIndices(region.points), command.color, 0.16);
        if (region.polygon) {
          ctx.save();
          polygonPath(region.polygon);
          ctx.fillStyle = command.color;
          ctx.globalAlpha = 0.14;
          ctx.fill();
          ctx.globalAlpha = 0.95;
          ctx.strokeStyle = command.color;
          ctx.lineWidth = 2;
          ctx.stroke();
          ctx.restore();
        }
      }
      // the operator's name at the first vertex or point
      const first = command.regions[0];
      const anchor = first && (first.polygon || first.points)[0];
      if (anchor) {
        const [sx, sy] = toScreen(anchor[0], anchor[1]);
        label(`${command.operator}${command.mine ? " (me)" : ""}`, sx + 6, sy - 10, command.color);
      }
    }
  }

  function label(text, x, y, color = "#e2e8f0") {
    if (S.labels) {
      S.labels.push([text, x, y, color]); // drawn at the end of the frame, on top
      return;
    }
    ctx.save();
    ctx.font = "600 12px DejaVu Sans, sans-serif";
    ctx.textBaseline = "middle";
    ctx.lineWidth = 3.5;
    ctx.strokeStyle = "rgba(5, 8, 12, 0.9)";
    ctx.strokeText(text, x, y);
    ctx.fillStyle = color;
    ctx.fillText(text, x, y);
    ctx.restore();
  }

  function eventColor(e) {
    return e.kind === "ee" ? "#00e676" : "#ff1744";
  }

  function drawEventAreas() {
    // The 1-sigma circle of each active event; the caller clips it to the workspace.
    for (const e of S.book.events) {
      if (e.status !== "active") continue;
      const [sx, sy] = toScreen(e.x, e.y);
      const r = Math.max(10, Math.sqrt(e.sigma[0]) * S.view.s);
      ctx.save();
      ctx.strokeStyle = eventColor(e);
      ctx.lineWidth = 2;
      ctx.setLineDash([6, 5]);
      ctx.beginPath();
      ctx.arc(sx, sy, r, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.restore();
    }
  }

  function drawEvents() {
    for (const e of S.book.events) {
      if (e.status !== "active") continue;
      const [sx, sy] = toScreen(e.x, e.y);
      const color = eventColor(e);
      ctx.save();
      ctx.fillStyle = color;
      ctx.strokeStyle = "#05080c";
      ctx.lineWidth = 2;
      if (e.kind === "ee") {
        star(sx, sy, 10, 4.5);
      } else {
        ctx.beginPath();
        ctx.moveTo(sx, sy - 11);
        ctx.lineTo(sx + 10, sy + 7);
        ctx.lineTo(sx - 10, sy + 7);
        ctx.closePath();
      }
      ctx.fill();
      ctx.stroke();
      ctx.restore();
      label(`${e.kind.toUpperCase()} ${e.id}`, sx + 14, sy - 12, color);
    }
  }

  function star(x, y, outer, inner) {
    ctx.beginPath();
    for (let i = 0; i < 10; i++) {
      const r = i % 2 ? inner : outer;
      const a = -Math.PI / 2 + (i * Math.PI) / 5;
      ctx.lineTo(x + r * Math.cos(a), y + r * Math.sin(a));
    }
    ctx.closePath();
  }

  function agentsList() {
    return S.state ? S.state.agents : [];
  }

  function trailBand(age) {
    // 0 (oldest shown) .. TRAIL_BANDS - 1 (newest); -1 once older than TRAIL_SECONDS.
    if (age > TRAIL_SECONDS) return -1;
    return Math.min(TRAIL_BANDS - 1, Math.floor((1 - age / TRAIL_SECONDS) * TRAIL_BANDS));
  }

  function drawTrails() {
    const now = nowS();
    ctx.save();
    ctx.lineCap = "round";
    ctx.lineJoin = "round";
    ctx.lineWidth = 2;
    for (const a of agentsList()) {
      const trail = S.trails.get(a.name);
      if (!trail || trail.length < 2) continue;
      ctx.strokeStyle = a.color;
      const dim = a.health === "lost" ? 0.4 : 1;
      // Consecutive segments of one age band make one path: a few strokes per agent.
      let band = null;
      for (let i = 1; i < trail.length; i++) {
        const b = trailBand(now - trail[i][2]);
        if (b < 0) continue;
        if (b !== band) {
          if (band !== null) ctx.stroke();
          band = b;
          ctx.globalAlpha = (0.06 + (0.8 * (b + 1)) / TRAIL_BANDS) * dim;
          ctx.beginPath();
          ctx.moveTo(...toScreen(trail[i - 1][0], trail[i - 1][1]));
        }
        ctx.lineTo(...toScreen(trail[i][0], trail[i][1]));
      }
      if (band !== null) ctx.stroke();
    }
    ctx.restore();
  }

  function drawAgents() {
    for (const a of agentsList()) {
      if (typeof a.x !== "number") continue;
      const [sx, sy] = toScreen(a.x, a.y);
      const lost = a.health === "lost";
      ctx.save();
      ctx.globalAlpha = lost ? 0.45 : 1;
      // heading wedge
      const heading = a.heading || 0;
      ctx.fillStyle = a.color;
      ctx.beginPath();
      ctx.moveTo(sx + 19 * Math.cos(heading), sy - 19 * Math.sin(heading));
      ctx.lineTo(sx + 9 * Math.cos(heading + 0.75), sy - 9 * Math.sin(heading + 0.75));
      ctx.lineTo(sx + 9 * Math.cos(heading - 0.75), sy - 9 * Math.sin(heading - 0.75));
      ctx.closePath();
      ctx.fill();
      // health ring
      if (a.health !== "ok") {
        ctx.strokeStyle = { warn: "#fbbf24", bad: "#f43f5e", lost: "#8aa0b8" }[a.health] || "#fbbf24";
        ctx.lineWidth = 3;
        ctx.setLineDash(a.health === "warn" ? [4, 3] : []);
        ctx.beginPath();
        ctx.arc(sx, sy, 14.5, 0, 2 * Math.PI);
        ctx.stroke();
        ctx.setLineDash([]);
      }
      // body
      ctx.beginPath();
      ctx.arc(sx, sy, 10, 0, 2 * Math.PI);
      ctx.fillStyle = a.color;
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.strokeStyle = "#05080c";
      ctx.stroke();
      ctx.fillStyle = "#05080c";
      ctx.font = "700 10px DejaVu Sans, sans-serif";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(a.role === "dd_blocker" ? "B" : (a.role || "?")[0].toUpperCase(), sx, sy + 0.5);
      ctx.restore();
      label(a.name, sx + 16, sy + 14, a.color);
    }
  }

  function drawDraft() {
    const d = S.draft;
    if (d.cells.size) drawCells(d.cells, "#fbbf24", 0.6);
    ctx.save();
    ctx.strokeStyle = "#fbbf24";
    ctx.fillStyle = "rgba(251, 191, 36, 0.22)";
    ctx.lineWidth = 2.5;
    for (const polygon of d.polygons) {
      polygonPath(polygon);
      ctx.fill();
      ctx.setLineDash([8, 5]);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    if (d.open.length) {
      ctx.beginPath();
      d.open.forEach(([x, y], i) => {
        const [sx, sy] = toScreen(x, y);
        if (i === 0) ctx.moveTo(sx, sy);
        else ctx.lineTo(sx, sy);
      });
      if (S.hover && S.tool === "polygon") ctx.lineTo(...toScreen(...S.hover));
      ctx.stroke();
      d.open.forEach(([x, y], i) => {
        const [sx, sy] = toScreen(x, y);
        ctx.beginPath();
        ctx.arc(sx, sy, i === 0 ? 9 : 6, 0, 2 * Math.PI);
        ctx.fillStyle = i === 0 ? "#fbbf24" : "#0b111a";
        ctx.fill();
        ctx.stroke();
      });
    }
    ctx.restore();
  }

  function drawHover() {
    if (!S.hover || !inside(S.hover)) return;
    if (S.tool === "shade" || S.tool === "erase") {
      const { w } = S.config.grid;
      const r = ((S.brush + 0.5) * lengths()[0] * S.view.s) / w;
      const [sx, sy] = toScreen(...S.hover);
      ctx.save();
      ctx.strokeStyle = S.tool === "shade" ? "#fbbf24" : "#f8fafc";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.arc(sx, sy, r, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.restore();
    }
  }

  function frame() {
    if (S.dirty) draw();
    requestAnimationFrame(frame);
  }

  // -- the draft -----------------------------------------------------------------------------

  function snapshotDraft() {
    S.undo.push({
      cells: new Set(S.draft.cells),
      polygons: S.draft.polygons.map((p) => p.slice()),
      open: S.draft.open.slice(),
    });
    if (S.undo.length > 50) S.undo.shift();
  }

  function draftChanged() {
    if (S.preview) S.previewStale = true;
    updateDraftBar();
    updateLegend();
    S.dirty = true;
  }

  function paint(point, erase) {
    const { w, h } = S.config.grid;
    const [ci, cj] = cellOf(point);
    const r = S.brush;
    let capped = false;
    for (let di = -r; di <= r; di++) {
      for (let dj = -r; dj <= r; dj++) {
        if (di * di + dj * dj > r * r + r * 0.8) continue;
        const i = ci + di;
        const j = cj + dj;
        if (i < 0 || j < 0 || i >= w || j >= h) continue;
        const index = j * w + i;
        if (erase) S.draft.cells.delete(index);
        else if (S.draft.cells.size < MAX_DRAFT_CELLS) S.draft.cells.add(index);
        else capped = true;
      }
    }
    if (capped && S.pointer && !S.pointer.warned) {
      S.pointer.warned = true;
      toast(`At most ${MAX_DRAFT_CELLS} shaded cells in one command: draw a polygon for large areas`, true);
    }
  }

  function paintStroke(from, to, erase) {
    const { w } = S.config.grid;
    const cell = lengths()[0] / w;
    const dist = Math.hypot(to[0] - from[0], to[1] - from[1]);
    const steps = Math.max(1, Math.ceil(dist / (cell * 0.5)));
    for (let k = 1; k <= steps; k++) {
      const t = k / steps;
      paint([from[0] + (to[0] - from[0]) * t, from[1] + (to[1] - from[1]) * t], erase);
    }
  }

  function closePolygon() {
    const open = S.draft.open;
    if (open.length < 3) {
      toast("A polygon needs at least 3 vertices", true);
      return;
    }
    snapshotDraft();
    S.draft.polygons.push(open.slice());
    S.draft.open = [];
    draftChanged();
  }

  function draftRegions() {
    const regions = [];
    if (S.draft.cells.size) {
      const points = [...S.draft.cells].sort((a, b) => a - b).map(cellCentre);
      regions.push({ points: points.map(([x, y]) => [+x.toFixed(6), +y.toFixed(6)]) });
    }
    const polygons = S.draft.polygons.slice();
    if (S.draft.open.length >= 3) polygons.push(S.draft.open.slice());
    for (const polygon of polygons) regions.push({ polygon: polygon.map(([x, y]) => [+x.toFixed(6), +y.toFixed(6)]) });
    return regions;
  }

  function hasDraft() {
    return S.draft.cells.size > 0 || S.draft.polygons.length > 0 || S.draft.open.length > 0;
  }

  function updateDraftBar() {
    const drawing = ["shade", "erase", "polygon"].includes(S.tool);
    $("#draftbar").classList.toggle("hidden", !drawing && !hasDraft());
    $("#brush-box").classList.toggle("hidden", !(S.tool === "shade" || S.tool === "erase"));
    const parts = [];
    if (S.draft.cells.size) parts.push(`<b>${S.draft.cells.size}</b> cells`);
    if (S.draft.polygons.length) parts.push(`<b>${S.draft.polygons.length}</b> polygon${S.draft.polygons.length > 1 ? "s" : ""}`);
    if (S.draft.open.length) parts.push(`${S.draft.open.length} vertices (double-tap to close)`);
    $("#draft-info").innerHTML = parts.length ? `Draft: ${parts.join(" · ")}` : "Draft: empty";
    const any = hasDraft();
    $("#btn-send").disabled = !any;
    $("#btn-preview").disabled = false;
    $("#btn-discard").disabled = !any;
    $("#btn-undo").disabled = S.undo.length === 0;
    updateHint();
  }

  const HINTS = {
    view: "Pick a tool on the left to shade a region, draw a polygon or place a drill.",
    shade: "Shade: drag a finger or the mouse over the area the swarm should cover.",
    erase: "Erase: drag over shaded cells, or tap a polygon to remove it.",
    polygon: "Polygon: tap the vertices, double-tap (or tap the first vertex) to close.",
    ee: "Drill EE: tap the map where the easter egg is.",
    dd: "Drill DD: tap the map where the disabling device is.",
  };

  function updateHint() {
    const hint = $("#hint");
    if (!S.state || !agentsList().length) {
      hint.textContent = S.live ? `No agent of swarm ${S.config ? S.config.swarm : ""} heard yet…` : "Connecting to the console…";
      return;
    }
    hint.textContent = HINTS[S.tool];
  }

  // -- pointer input -------------------------------------------------------------------------

  function setTool(tool) {
    if (S.tool === "polygon" && tool !== "polygon" && S.draft.open.length >= 3) closePolygon();
    S.tool = tool;
    for (const button of document.querySelectorAll(".tool")) button.classList.toggle("active", button.dataset.tool === tool);
    canvas.className = `tool-${tool}`;
    updateDraftBar();
    S.dirty = true;
  }

  canvas.addEventListener("pointerdown", (e) => {
    if (!e.isPrimary || !S.config) return;
    e.preventDefault();
    canvas.setPointerCapture(e.pointerId);
    const screen = eventPoint(e);
    const world = toWorld(...screen);
    S.pointer = { id: e.pointerId, start: screen, t0: performance.now(), last: world, moved: false, warned: false };
    S.hover = world;
    if ((S.tool === "shade" || S.tool === "erase") && inside(world)) {
      snapshotDraft();
      paint(world, S.tool === "erase");
      draftChanged();
    }
  });

  canvas.addEventListener("pointermove", (e) => {
    if (!S.config) return;
    const screen = eventPoint(e);
    const world = toWorld(...screen);
    S.hover = world;
    S.dirty = true;
    const p = S.pointer;
    if (!p || p.id !== e.pointerId) return;
    if (Math.hypot(screen[0] - p.start[0], screen[1] - p.start[1]) > TAP_MOVE_PX) p.moved = true;
    if (S.tool === "shade" || S.tool === "erase") {
      const events = e.getCoalescedEvents ? e.getCoalescedEvents() : [e];
      let last = p.last;
      for (const ce of events.length ? events : [e]) {
        const wp = toWorld(...eventPoint(ce));
        paintStroke(last, wp, S.tool === "erase");
        last = wp;
      }
      p.last = last;
      draftChanged();
    }
  });

  function endPointer(e, cancelled) {
    const p = S.pointer;
    if (!p || p.id !== e.pointerId) return;
    S.pointer = null;
    if (e.pointerType !== "mouse") S.hover = null;
    if (cancelled) return;
    const screen = eventPoint(e);
    const tap = !p.moved && performance.now() - p.t0 < 600;
    if (tap) handleTap(toWorld(...screen), screen);
    S.dirty = true;
  }

  canvas.addEventListener("pointerup", (e) => endPointer(e, false));
  canvas.addEventListener("pointercancel", (e) => endPointer(e, true));
  canvas.addEventListener("pointerleave", (e) => {
    if (e.pointerType === "mouse" && !S.pointer) {
      S.hover = null;
      S.dirty = true;
    }
  });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());

  function handleTap(world, screen) {
    const now = performance.now();
    const last = S.lastTap;
    const double = last && now - last.t < DOUBLE_TAP_MS && Math.hypot(screen[0] - last.screen[0], screen[1] - last.screen[1]) < DOUBLE_TAP_PX;
    S.lastTap = double ? null : { t: now, screen };
    if (S.tool === "polygon") {
      const open = S.draft.open;
      if (double) {
        // the first tap of the double-tap added a vertex there already
        if (open.length >= 3) closePolygon();
        else toast("A polygon needs at least 3 vertices", true);
        return;
      }
      if (open.length >= 3) {
        const [fx, fy] = toScreen(...open[0]);
        if (Math.hypot(screen[0] - fx, screen[1] - fy) < 18) {
          closePolygon();
          return;
        }
      }
      if (!inside(world)) {
        toast("That point lies outside the workspace", true);
        return;
      }
      snapshotDraft();
      open.push(world);
      draftChanged();
    } else if (S.tool === "erase") {
      const index = S.draft.polygons.findIndex((p) => pointInPolygon(world, p));
      if (index >= 0) {
        snapshotDraft();
        S.draft.polygons.splice(index, 1);
        draftChanged();
      }
    } else if (S.tool === "ee" || S.tool === "dd") {
      if (!inside(world)) {
        toast("That point lies outside the workspace", true);
        return;
      }
      placeEvent(S.tool, world);
    }
  }

  async function placeEvent(kind, [x, y]) {
    setTool("view");
    try {
      const result = await post("/api/event", { kind, x: +x.toFixed(5), y: +y.toFixed(5) });
      toast(`Drill ${kind.toUpperCase()} ${result.id} sent at (${x.toFixed(2)}, ${y.toFixed(2)})`);
    } catch (err) {
      toast(err.message, true);
    }
  }

  // -- actions -------------------------------------------------------------------------------

  async function preview() {
    try {
      const result = await post("/api/preview", { regions: draftRegions(), weight: S.weight, role: S.role });
      S.preview = decodeGrid(result.grid);
      S.previewStale = false;
      $('#layer-seg [data-layer="preview"]').disabled = false;
      setLayer("preview");
      refreshImages();
      const n = result.regions;
      toast(n ? `Preview of the ${S.role} target with your ${n === 1 ? "region" : `${n} regions`}: not sent yet` : `Preview of the ${S.role} target without your regions`);
    } catch (err) {
      toast(err.message, true);
    }
  }

  async function send() {
    const regions = draftRegions();
    if (!regions.length) {
      toast("Shade an area or draw a polygon first", true);
      return;
    }
    const button = $("#btn-send");
    button.disabled = true;
    try {
      const result = await post("/api/command", { action: "set", regions, weight: S.weight });
      toast(`Sent ${result.id} (${describeRegions(regions)}) to swarm ${S.config.swarm}`);
      discard(true);
      if (S.layer === "preview") setLayer("target");
      setTool("view");
    } catch (err) {
      toast(err.message, true);
    } finally {
      updateDraftBar();
    }
  }

  function discard(quiet) {
    if (hasDraft() && quiet !== true) snapshotDraft();
    S.draft = { cells: new Set(), polygons: [], open: [] };
    if (quiet === true) S.undo = [];
    S.preview = null;
    S.images.preview = null;
    $('#layer-seg [data-layer="preview"]').disabled = true;
    if (S.layer === "preview") setLayer("target");
    draftChanged();
  }

  let clearArmed = 0;
  async function clearMine() {
    const button = $("#btn-clear");
    if (!clearArmed) {
      button.classList.add("armed");
      button.textContent = "Tap again to clear my regions";
      clearArmed = setTimeout(() => {
        clearArmed = 0;
        button.classList.remove("armed");
        button.textContent = "Clear my regions";
      }, 3000);
      return;
    }
    clearTimeout(clearArmed);
    clearArmed = 0;
    button.classList.remove("armed");
    button.textContent = "Clear my regions";
    try {
      const result = await post("/api/command", { action: "clear" });
      toast(`Your regions are cleared (${result.id})`);
    } catch (err) {
      toast(err.message, true);
    }
  }

  async function reviseEvent(id, action, to) {
    try {
      const result = await post("/api/event/revise", to ? { id, action, to } : { id, action });
      toast(action === "clear" ? `${id} cleared` : `${id} is now ${result.kind.toUpperCase()}`);
    } catch (err) {
      toast(err.message, true);
    }
  }

  function setLayer(layer) {
    S.layer = layer;
    for (const b of document.querySelectorAll("#layer-seg button")) b.classList.toggle("on", b.dataset.layer === layer);
    for (const f of document.querySelectorAll(".minimaps figure")) f.classList.toggle("on", f.dataset.layer === layer);
    updateLegend();
    S.dirty = true;
  }

  // -- panels --------------------------------------------------------------------------------

  function renderAgents() {
    const list = $("#agents");
    const agents = agentsList();
    $("#agents-count").textContent = agents.length;
    if (!agents.length) {
      list.replaceChildren(el("li", { class: "empty", text: "no agent heard yet" }));
      return;
    }
    const rows = agents.map((a) => {
      const position = typeof a.x === "number" ? `(${fmt(a.x, 3)}, ${fmt(a.y, 3)})` : "no position";
      return el(
        "li",
        { class: `agent ${a.health}`, "data-agent": a.name, "data-x": a.x, "data-y": a.y, "data-health": a.health },
        el("span", { class: "dot", style: { background: a.color } }),
        el("span", {}, el("span", { class: "name", text: a.name }), el("span", { class: "role", text: a.role || "" })),
        el("span", { class: `badge ${a.health}`, text: a.health_text || a.health }),
        el(
          "span",
          { class: "sub" },
          el("span", { class: "pos", text: position }),
          el("span", { text: `ε ${fmtMetric(a.metric)}` }),
          el("span", { text: `${a.peers ?? 0} peers` }),
          el("span", { text: `φ rev ${a.phi_revision ?? "–"}` }),
        ),
      );
    });
    list.replaceChildren(...rows);
  }

  function renderBook() {
    const events = S.book.events.slice().sort((a, b) => (a.status === b.status ? b.time - a.time : a.status === "active" ? -1 : 1));
    $("#events-count").textContent = events.filter((e) => e.status === "active").length;
    const list = $("#events");
    if (!events.length) list.replaceChildren(el("li", { class: "empty", text: "no events" }));
    else
      list.replaceChildren(
        ...events.map((e) =>
          el(
            "li",
            { class: `event ${e.status}`, "data-event": e.id },
            el("span", { class: `kind ${e.kind}`, text: e.kind.toUpperCase() }),
            el("span", { class: "id", text: e.id }),
            e.status === "active"
              ? el(
                  "span",
                  { class: "acts" },
                  el("button", { class: "btn small", text: e.kind === "ee" ? "→ DD" : "→ EE", onclick: () => reviseEvent(e.id, "convert", e.kind === "ee" ? "dd" : "ee") }),
                  el("button", { class: "btn small", text: "Clear", onclick: () => reviseEvent(e.id, "clear") }),
                )
              : el("span", { class: "muted", text: "cleared" }),
            el("span", { class: "sub", text: `(${fmt(e.x, 3)}, ${fmt(e.y, 3)}) · by ${e.origin} · rev ${e.revision} · ${ago(e.time)}` }),
          ),
        ),
      );
    const commands = S.book.commands;
    const clist = $("#commands");
    if (!commands.length) clist.replaceChildren(el("li", { class: "empty", text: "no operator has sent regions" }));
    else
      clist.replaceChildren(
        ...commands.map((c) =>
          el(
            "li",
            { class: "cmd", "data-command": c.id },
            el("span", { class: "swatch", style: { background: c.color } }),
            el("span", { class: "op", text: `${c.operator}${c.mine ? " (me)" : ""}` }),
            el("div", { class: "sub", text: c.action === "set" ? `${c.id}: ${describeRegions(c.regions)}, weight ${c.weight} · ${ago(c.time)}` : `${c.id}: cleared · ${ago(c.time)}` }),
          ),
        ),
      );
    const mine = commands.find((c) => c.mine);
    $("#mine").textContent = !mine ? "none sent" : mine.action === "set" ? `${mine.id}: ${describeRegions(mine.regions)}` : `${mine.id}: cleared`;
  }

  function describeRegions(regions) {
    const cells = regions.filter((r) => r.points).reduce((n, r) => n + r.points.length, 0);
    const polygons = regions.filter((r) => r.polygon).length;
    const parts = [];
    if (cells) parts.push(`${cells} cells`);
    if (polygons) parts.push(`${polygons} polygon${polygons > 1 ? "s" : ""}`);
    return parts.join(" + ") || "no region";
  }

  function renderConnected() {
    const c = S.state.connected;
    const facts = [
      ["Agents live", c.agents_alive.length ? `${c.agents_alive.length}: ${c.agents_alive.join(", ")}` : "none"],
      ["Zenoh links", `${c.zenoh_peers} peer${c.zenoh_peers === 1 ? "" : "s"}, ${c.zenoh_routers} router${c.zenoh_routers === 1 ? "" : "s"}`],
      ["Operators", c.operators.length ? c.operators.map((o) => `${o.name}${o.active ? "" : " (cleared)"}`).join(", ") : "none yet"],
      ["This console", `${S.config.operator} · ${c.viewers} viewer${c.viewers === 1 ? "" : "s"}`],
      ["Rejected", `${c.rejected} bad message${c.rejected === 1 ? "" : "s"}`],
    ];
    $("#connected").replaceChildren(...facts.flatMap(([k, v]) => [el("dt", { text: k }), el("dd", { text: v })]));
  }

  function renderHeader() {
    const st = S.state;
    const agents = agentsList();
    const live = agents.filter((a) => a.alive).length;
    const ok = agents.filter((a) => a.health === "ok").length;
    $("#agents-chip").textContent = `${agents.length} agents · ${live} live · ${ok} healthy`;
    $("#metric-chip").textContent = `ε ${fmtMetric(st.metric)}`;
  }

  // -- the stream ----------------------------------------------------------------------------

  function setLive(live) {
    S.live = live;
    const chip = $("#link-chip");
    chip.classList.toggle("link-up", live);
    chip.classList.toggle("link-down", !live);
    chip.textContent = live ? "live" : "reconnecting…";
    document.body.dataset.live = live ? "1" : "0";
  }

  function appendTrail(a) {
    if (typeof a.x !== "number") return;
    let trail = S.trails.get(a.name);
    if (!trail) S.trails.set(a.name, (trail = []));
    const last = trail[trail.length - 1];
    const now = nowS();
    if (!last || Math.hypot(a.x - last[0], a.y - last[1]) >= TRAIL_STEP) {
      trail.push([a.x, a.y, now]);
      if (trail.length > TRAIL_POINTS) trail.splice(0, trail.length - TRAIL_POINTS);
    }
    // Forget what no longer shows (keep one point before the window to start the line).
    let old = 0;
    while (old + 1 < trail.length && now - trail[old + 1][2] > TRAIL_SECONDS) old++;
    if (old) trail.splice(0, old);
  }

  function connect() {
    const source = new EventSource("/api/stream");
    const on = (name, handler) =>
      source.addEventListener(name, (message) => {
        S.lastMessage = performance.now();
        if (!S.live) setLive(true);
        try {
          handler(JSON.parse(message.data));
        } catch (err) {
          console.error(name, err);
        }
      });
    on("hello", (data) => {
      // [x, y, age in s] from the server, placed on this page's clock.
      const now = nowS();
      S.trails = new Map(
        Object.entries(data.trails).map(([name, points]) => [
          name,
          points.map(([x, y, age]) => [x, y, now - (age || 0)]),
        ]),
      );
    });
    on("state", (data) => {
      S.state = data;
      for (const a of data.agents) appendTrail(a);
      renderAgents();
      renderConnected();
      renderHeader();
      updateHint();
      document.body.dataset.ready = "1";
      document.body.dataset.agents = String(data.agents.length);
      S.dirty = true;
    });
    on("book", (data) => {
      S.book = data;
      renderBook();
      S.dirty = true;
    });
    on("coverage", (data) => {
      const grid = data.grid ? decodeGrid(data.grid) : null;
      S.coverage = grid ? Object.assign(grid, { agents: data.agents, weight: data.weight_s }) : null;
      refreshImages();
    });
    on("targets", (data) => {
      S.targets = {};
      for (const [role, grid] of Object.entries(data.roles)) S.targets[role] = decodeGrid(grid);
      refreshImages();
    });
    source.addEventListener("error", () => setLive(false));
  }

  setInterval(() => {
    $("#clock").textContent = new Date().toLocaleTimeString([], { hour12: false });
    if (S.live && performance.now() - S.lastMessage > 4000) setLive(false);
    drawMinimap("#mini-target", S.images.target);
    drawMinimap("#mini-coverage", S.images.coverage);
  }, 1000);

  async function start() {
    let config = null;
    while (!config) {
      try {
        const response = await fetch("/api/config");
        if (response.ok) config = await response.json();
      } catch (err) {
        /* the server may be starting: try again */
      }
      if (!config) await new Promise((r) => setTimeout(r, 2000));
    }
    S.config = config;
    S.role = config.default_role || config.roles[0] || "";
    $("#swarm-chip").textContent = `swarm ${config.swarm} · operator ${config.operator}`;
    document.title = `${config.swarm} · swarmd console`;
    const select = $("#role");
    select.replaceChildren(...config.roles.map((r) => el("option", { value: r, text: r })));
    select.value = S.role;
    if (config.background) {
      S.background = new Image();
      S.background.onload = () => (S.dirty = true);
      S.background.src = config.background;
    }
    renderBook();
    updateDraftBar();
    setLayer("target");
    connect();
    requestAnimationFrame(frame);
  }

  // -- wiring --------------------------------------------------------------------------------

  for (const button of document.querySelectorAll(".tool")) button.addEventListener("click", () => setTool(button.dataset.tool));
  for (const button of document.querySelectorAll("#layer-seg button")) button.addEventListener("click", () => setLayer(button.dataset.layer));
  for (const figure of document.querySelectorAll(".minimaps figure")) figure.addEventListener("click", () => setLayer(figure.dataset.layer));
  $("#role").addEventListener("change", (e) => {
    S.role = e.target.value;
    if (S.preview) S.previewStale = true;
    refreshImages();
  });
  $("#brush").addEventListener("input", (e) => {
    S.brush = +e.target.value;
    S.dirty = true;
  });
  $("#weight").addEventListener("change", (e) => {
    const w = +e.target.value;
    if (isFinite(w) && w > 0) S.weight = w;
    else e.target.value = S.weight;
    if (S.preview) S.previewStale = true;
  });
  $("#btn-preview").addEventListener("click", preview);
  $("#btn-send").addEventListener("click", send);
  $("#btn-discard").addEventListener("click", () => discard(false));
  $("#btn-undo").addEventListener("click", () => {
    const previous = S.undo.pop();
    if (previous) S.draft = previous;
    draftChanged();
  });
  $("#btn-clear").addEventListener("click", clearMine);
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
    if (e.key === "Enter" && S.tool === "polygon" && S.draft.open.length >= 3) closePolygon();
    if (e.key === "Escape") setTool("view");
    if ((e.ctrlKey || e.metaKey) && e.key === "z") $("#btn-undo").click();
  });
  new ResizeObserver(() => (S.dirty = true)).observe(canvas);

  // A read-only window for tests and debugging: map workspace points to client pixels.
  window.swarmConsole = {
    toClient(x, y) {
      const rect = canvas.getBoundingClientRect();
      const [sx, sy] = toScreen(x, y);
      return [rect.left + sx, rect.top + sy];
    },
    draft: () => ({ cells: S.draft.cells.size, polygons: S.draft.polygons.length, open: S.draft.open.length }),
    layer: () => S.layer,
  };

  start();
})();
