// labrig live view: polls /api/data and draws the min/max envelopes on canvases.
// Hand-written for labrig, no libraries. Part of labrig, MIT licence (see pyproject.toml).
"use strict";

(function () {
  const POLL_MS = 250;
  const LABELS = { accel: "follower acceleration", tach: "crank speed", current: "motor current",
                   strain_bridge: "strain bridge output" };
  const UNITS = { "m/s^2": "m/s²", "1": "" };
  const COLORS = ["#2f6db5", "#2a8a4a", "#9a5b00", "#6b3fa0", "#1f7f86", "#a03f6b"];
  const PAD = { left: 78, right: 14, top: 22, bottom: 26 };

  const state = { meta: null, lastBucket: -1, data: null, polls: 0, draws: 0, impactsDrawn: 0,
                  tEnd: 0, errors: 0, ranges: [] };
  window.labrigLive = state;  // read by the browser test

  let ring = null;  // {n, ids: Float64Array, lo: [Float64Array], hi: [Float64Array]}
  const panels = [];
  // the envelope the page holds for channel c, bucket id (NaN if it has none): for the browser test
  state.ringLow = function (c, id) { return ring && ring.ids[id % ring.n] === id ? ring.lo[c][id % ring.n] : NaN; };

  function el(id) { return document.getElementById(id); }

  function setup(meta) {
    state.meta = meta;
    el("what").textContent = meta.title ? "— " + meta.title : "";
    const n = meta.n_buckets;
    ring = { n: n, ids: new Float64Array(n).fill(-1), lo: [], hi: [] };
    const box = el("panels");
    box.textContent = "";
    meta.channels.forEach(function (ch, i) {
      ring.lo.push(new Float64Array(n));
      ring.hi.push(new Float64Array(n));
      const div = document.createElement("div");
      div.className = "panel";
      const canvas = document.createElement("canvas");
      canvas.height = i === meta.channels.length - 1 ? 170 : 150;
      canvas.dataset.channel = ch.name;
      div.appendChild(canvas);
      box.appendChild(div);
      const units = UNITS[ch.units] !== undefined ? UNITS[ch.units] : ch.units;
      panels.push({ canvas: canvas, index: i, name: ch.name, color: COLORS[i % COLORS.length],
                    label: (LABELS[ch.name] || ch.physical_name) + (units ? " [" + units + "]" : ""),
                    last: i === meta.channels.length - 1 });
      state.ranges.push(null);
    });
  }

  function store(env, first) {
    const nch = env.lo.length;
    for (let k = 0; k < env.lo[0].length; k++) {
      const id = first + k, slot = id % ring.n;
      ring.ids[slot] = id;
      for (let c = 0; c < nch; c++) {
        const a = env.lo[c][k], b = env.hi[c][k];
        ring.lo[c][slot] = a === null ? NaN : a;
        ring.hi[c][slot] = b === null ? NaN : b;
      }
    }
  }

  function niceStep(span, target) {
    const raw = span / Math.max(1, target);
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / p;
    return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
  }

  function fmt(v, step) {
    const d = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return v.toFixed(Math.min(d, 6));
  }

  function sizeCanvas(canvas) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = Number(canvas.getAttribute("height"));
    if (canvas.width !== Math.round(w * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.style.height = h + "px";
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(canvas.width / w, 0, 0, canvas.width / w, 0, 0);
    return { ctx: ctx, w: w, h: h };
  }

  // per-pixel-column min/max of the buckets in view: a second min/max stage, so no spike is lost
  function columns(c, t0, t1, width) {
    const lo = new Float64Array(width).fill(Infinity), hi = new Float64Array(width).fill(-Infinity);
    const bs = state.meta.bucket_s, last = state.lastBucket;
    for (let id = Math.max(0, last - ring.n + 1); id <= last; id++) {
      const slot = id % ring.n;
      if (ring.ids[slot] !== id) continue;
      const a = ring.lo[c][slot], b = ring.hi[c][slot];
      if (!(a === a) || !(b === b)) continue;  // NaN: no sample (a gap)
      const t = id * bs;
      if (t + bs < t0 || t > t1) continue;
      const px = Math.min(width - 1, Math.max(0, Math.floor((t - t0) / (t1 - t0) * width)));
      if (a < lo[px]) lo[px] = a;
      if (b > hi[px]) hi[px] = b;
    }
    return { lo: lo, hi: hi };
  }

  function yRange(p, cols) {
    let mn = Infinity, mx = -Infinity;
    for (let i = 0; i < cols.lo.length; i++) {
      if (cols.lo[i] < mn) mn = cols.lo[i];
      if (cols.hi[i] > mx) mx = cols.hi[i];
    }
    if (!isFinite(mn)) return state.ranges[p.index] || [0, 1];
    if (mx - mn < 1e-9 * Math.max(1, Math.abs(mx))) { mn -= 0.5; mx += 0.5; }
    const padv = 0.06 * (mx - mn);
    let r = [mn - padv, mx + padv];
    const old = state.ranges[p.index];
    if (old) {  // grow at once, shrink slowly: the axis does not jitter
      r = [Math.min(r[0], old[0] + 0.1 * (r[0] - old[0])), Math.max(r[1], old[1] + 0.1 * (r[1] - old[1]))];
    }
    state.ranges[p.index] = r;
    return r;
  }

  function drawPanel(p, t0, t1, d) {
    const s = sizeCanvas(p.canvas), ctx = s.ctx;
    const x0 = PAD.left, x1 = s.w - PAD.right, y0 = PAD.top, y1 = s.h - PAD.bottom;
    const pw = Math.max(10, Math.floor(x1 - x0));
    ctx.clearRect(0, 0, s.w, s.h);
    const cols = columns(p.index, t0, t1, pw);
    const r = yRange(p, cols);
    const X = function (t) { return x0 + (t - t0) / (t1 - t0) * (x1 - x0); };
    const Y = function (v) { return y1 - (v - r[0]) / (r[1] - r[0]) * (y1 - y0); };
    // grid and axes
    ctx.font = "11px system-ui, 'DejaVu Sans', sans-serif";
    ctx.strokeStyle = "#e6e8ec"; ctx.fillStyle = "#39404d"; ctx.lineWidth = 1;
    const ys = niceStep(r[1] - r[0], 4);
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (let v = Math.ceil(r[0] / ys) * ys; v <= r[1]; v += ys) {
      const y = Math.round(Y(v)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x0, y); ctx.lineTo(x1, y); ctx.stroke();
      ctx.fillText(fmt(v, ys), x0 - 6, y);
    }
    const xs = niceStep(t1 - t0, 10);
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    for (let t = Math.ceil(t0 / xs) * xs; t <= t1; t += xs) {
      const x = Math.round(X(t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke();
      if (p.last) ctx.fillText(fmt(t, xs), x, y1 + 4);
    }
    if (p.last) {
      ctx.textAlign = "right";
      ctx.fillText("session time [s]", x1, y1 + 13);
    }
    ctx.strokeStyle = "#9aa0aa";
    ctx.strokeRect(x0 + 0.5, y0 + 0.5, x1 - x0 - 1, y1 - y0 - 1);
    // channel label above the plot, left: never over the data
    ctx.textAlign = "left"; ctx.textBaseline = "bottom"; ctx.fillStyle = "#1d2330";
    ctx.font = "600 12px system-ui, 'DejaVu Sans', sans-serif";
    ctx.fillText(p.label, x0, y0 - 5);
    ctx.save();
    ctx.beginPath(); ctx.rect(x0, y0, x1 - x0, y1 - y0); ctx.clip();
    // gaps
    d.gaps.forEach(function (g) {
      const a = Math.max(X(g[0]), x0), b = Math.min(X(g[0] + g[1]), x1);
      if (b > a) { ctx.fillStyle = "rgba(150,155,165,0.35)"; ctx.fillRect(a, y0, Math.max(2, b - a), y1 - y0); }
    });
    // crank index pulses
    ctx.strokeStyle = "#8a8f99"; ctx.setLineDash([4, 4]);
    d.index_t_s.forEach(function (t) {
      if (t < t0) return;
      const x = Math.round(X(t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke();
    });
    ctx.setLineDash([]);
    // envelope: one vertical bar per pixel column from min to max, joined to its neighbour
    ctx.fillStyle = p.color;
    let prevLo = NaN, prevHi = NaN;
    for (let i = 0; i < pw; i++) {
      const a = cols.lo[i], b = cols.hi[i];
      if (!isFinite(a)) { prevLo = prevHi = NaN; continue; }
      let top = Y(b), bot = Y(a);
      if (prevHi === prevHi) { top = Math.min(top, Y(prevLo)); bot = Math.max(bot, Y(prevHi)); }
      ctx.fillRect(x0 + i, top, 1, Math.max(1, bot - top));
      prevLo = a; prevHi = b;
    }
    // impacts on the acceleration panel
    if (p.name === "accel") {
      let shown = 0, minor = 0;
      d.impacts.forEach(function (imp) {
        const t = imp[0];
        if (t < t0 || t > t1) return;
        const x = X(t);
        // the marker sits on the envelope's extreme in that column, clipped to the plot
        const col = Math.min(pw - 1, Math.max(0, Math.floor(x - x0)));
        let v = cols.hi[col];
        if (isFinite(cols.lo[col]) && Math.abs(cols.lo[col]) > Math.abs(v)) v = cols.lo[col];
        const y = isFinite(v) ? Math.min(y1 - 5, Math.max(y0 + 5, Y(v))) : y0 + 5;
        if (!imp[2]) {  // a minor transient (not in an impact cluster, the analysis' rule): a hollow grey ring
          ctx.strokeStyle = "rgba(100,100,100,0.8)"; ctx.lineWidth = 1.2;
          ctx.beginPath(); ctx.arc(x, y, 3.5, 0, 2 * Math.PI); ctx.stroke();
          minor++;
          return;
        }
        ctx.strokeStyle = "rgba(214,39,40,0.35)"; ctx.lineWidth = 1;
        ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke();
        ctx.fillStyle = "#d62728";
        ctx.beginPath(); ctx.arc(x, y, 4.5, 0, 2 * Math.PI); ctx.fill();
        shown++;
      });
      state.minorDrawn = minor;
      state.impactsDrawn = shown;
    }
    ctx.restore();
  }

  function drawRevs(d) {
    const canvas = el("revs");
    const s = sizeCanvas(canvas), ctx = s.ctx;
    const x0 = PAD.left, x1 = s.w - PAD.right, y0 = 12, y1 = s.h - 34;
    ctx.clearRect(0, 0, s.w, s.h);
    const revs = d.revolutions;
    let mx = 1;
    revs.forEach(function (r) { mx = Math.max(mx, r.impacts); });
    const top = mx + 1, ystep = niceStep(top, 4) < 1 ? 1 : niceStep(top, 4);
    const Y = function (v) { return y1 - v / top * (y1 - y0); };
    ctx.font = "11px system-ui, 'DejaVu Sans', sans-serif";
    ctx.strokeStyle = "#e6e8ec"; ctx.fillStyle = "#39404d";
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (let v = 0; v <= top; v += ystep) {
      const y = Math.round(Y(v)) + 0.5;
      ctx.beginPath(); ctx.moveTo(x0, y); ctx.lineTo(x1, y); ctx.stroke();
      ctx.fillText(String(v), x0 - 6, y);
    }
    ctx.save();
    ctx.translate(14, (y0 + y1) / 2); ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center"; ctx.fillText("impacts", 0, 0);
    ctx.restore();
    ctx.strokeStyle = "#9aa0aa";
    ctx.strokeRect(x0 + 0.5, y0 + 0.5, x1 - x0 - 1, y1 - y0 - 1);
    const slots = Math.max(revs.length, 20), bw = (x1 - x0) / slots;
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    const every = Math.ceil(slots / 20);
    // the revolutions still counting (not ended, or the detector has not reported up to their end yet)
    const pending = revs.findIndex(function (r) { return !r.complete; });
    if (pending >= 0) {
      ctx.fillStyle = "rgba(120,128,140,0.12)";
      ctx.fillRect(x0 + pending * bw, y0 + 1, revs.length * bw - pending * bw, y1 - y0 - 2);
      ctx.fillStyle = "#5b6270"; ctx.textAlign = "left"; ctx.textBaseline = "top";
      ctx.fillText("counting", x0 + pending * bw + 3, y0 + 3);
      ctx.textAlign = "center";
    }
    revs.forEach(function (r, i) {
      const x = x0 + i * bw;
      ctx.fillStyle = r.complete ? "#d62728" : "rgba(214,39,40,0.35)";
      const y = Y(r.impacts);
      ctx.fillRect(x + 0.15 * bw, y, 0.7 * bw, y1 - y);
      ctx.fillStyle = "#39404d";
      if (i % every === 0 || i === revs.length - 1) ctx.fillText(String(r.revolution), x + bw / 2, y1 + 4);
    });
    ctx.textAlign = "right";
    ctx.fillText("revolution (counted from the first crank index pulse seen)", x1, y1 + 17);
  }

  function draw() {
    const d = state.data;
    if (!d || !d.ready || !ring) return;
    const w = state.meta.window_s, t1 = Math.max(d.t_end_s, w), t0 = t1 - w;
    panels.forEach(function (p) { drawPanel(p, t0, t1, d); });
    drawRevs(d);
    state.draws++;
  }

  function header(d) {
    const st = d.stats || {};
    const num = function (v, digits) { return v === null || v === undefined ? "–" : Number(v).toFixed(digits); };
    el("rpm").textContent = num(st.crank_rpm, 1);
    el("t").textContent = num(d.t_end_s, 2);
    el("rate").textContent = num(st.rate_hz, 0);
    el("nimp").textContent = st.impacts || 0;
    el("nrev").textContent = st.revolutions || 0;
    el("ngap").textContent = st.gaps || 0;
    el("lost").textContent = (st.lost_samples !== undefined ? st.lost_samples : st.gap_samples) || 0;
    el("corrupt").textContent = st.corrupt_frames || 0;
    const s = el("status");
    s.textContent = d.status + (d.status_reason ? " — " + d.status_reason : "");
    s.className = "status " + d.status;
    const ul = el("warnings");
    ul.textContent = "";
    (d.warnings || []).forEach(function (w) {
      const li = document.createElement("li"); li.textContent = w; ul.appendChild(li);
    });
  }

  function offline() {
    const s = el("status");
    s.textContent = "offline (the recording process has ended)";
    s.className = "status offline";
  }

  async function poll() {
    try {
      if (!state.meta || !state.meta.ready) {
        const meta = await (await fetch("/api/meta", { cache: "no-store" })).json();
        if (!meta.ready) { setTimeout(poll, POLL_MS); return; }
        setup(meta);
      }
      const resp = await fetch("/api/data?since=" + state.lastBucket, { cache: "no-store" });
      const d = await resp.json();
      state.polls++;
      if (d.ready) {
        store(d.envelope, d.envelope.first_bucket);
        state.lastBucket = d.last_bucket;
        state.tEnd = d.t_end_s;
        state.data = d;
        header(d);
        window.requestAnimationFrame(draw);
      }
      setTimeout(poll, POLL_MS);
    } catch (e) {
      state.errors++;
      offline();
      setTimeout(poll, 4 * POLL_MS);
    }
  }

  window.addEventListener("resize", function () { window.requestAnimationFrame(draw); });
  poll();
})();
