// headingctl live tuner: the page's logic. No libraries, no network beyond this server.
//
// Every field is sent to the server as typed (a number where it reads as one, the text
// otherwise), and the server is the one validator: a 422 names the field, and its message
// is shown next to it. Requests of one kind are coalesced, latest wins: at most one is in
// flight, and inputs made meanwhile are sent together when it returns. The plots are drawn
// on canvases by the small plotting code below.
"use strict";

(() => {
  const DEG = Math.PI / 180;
  const $ = (id) => document.getElementById(id);
  const NUMBER = /^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/;

  // What the browser tests read: per input, the time until a redraw showed it [ms].
  const tuner = (window.tuner = {
    ready: false, latencies: [], redraws: 0, simulations: 0, designs: 0, uploads: 0,
    lastRun: null, lastBound: null, lastDesign: null,
    plots: {},  // canvas id -> the axis labels and legend entries last drawn
  });
  const state = { vehicle: null, vehicleId: null, run: null, bound: null, innerKa: null,
                  innerDoc: null };

  // ---- fields ----------------------------------------------------------------------------

  function typed(id) {
    const text = $(id).value.trim();
    if (text === "") return null;
    return NUMBER.test(text) ? Number(text) : text;
  }
  // whether a time-optimal bound was computed for this run: the same speed, the same plant
  function boundFits(bound, run) {
    return Math.abs(bound.speed - run.inputs.speed) < 1e-12 && Object.is(bound.plant, run.plant);
  }

  function fmt(x, digits = 4) {
    if (x === null || x === undefined || !Number.isFinite(x)) return "n/a";
    return String(Number(x.toPrecision(digits)));
  }

  const SLIDERS = {
    speed: { to: (x) => x, from: (s) => s },
    kp: { to: Math.log10, from: (s) => 10 ** s },
    yaw_rate_gain: { to: (x) => x, from: (s) => s },
    inner_gain: { to: Math.log10, from: (s) => 10 ** s },
  };
  function syncSlider(name) {
    const v = typed(name);
    const s = $(name + "-slider");
    if (typeof v === "number" && Number.isFinite(SLIDERS[name].to(v))) s.value = SLIDERS[name].to(v);
  }
  function innerMode() { return $("inner-mode").value; }
  function hasInnerLoop() {
    const a = (state.vehicle?.actuators || []).find((x) => x.name === $("actuator").value);
    return a ? a.inner_loop : true;
  }

  // ---- errors, per kind of request -------------------------------------------------------

  const errors = {};  // channel -> field -> message
  function setErrors(channel, detail) {
    errors[channel] = {};
    for (const e of detail || []) {
      const f = e.field || "body";
      const known = document.querySelector(`[data-err="${CSS.escape(f)}"]`) ? f : "body";
      errors[channel][known] = errors[channel][known] ? `${errors[channel][known]}; ${e.msg}` : e.msg;
    }
    renderErrors();
  }
  function renderErrors() {
    for (const el of document.querySelectorAll("[data-err]")) {
      const f = el.dataset.err;
      const msgs = Object.values(errors).map((c) => c[f]).filter(Boolean);
      el.textContent = [...new Set(msgs)].join("; ");
      const input = document.querySelector(`[data-field="${CSS.escape(f)}"]`);
      if (input) input.setAttribute("aria-invalid", msgs.length ? "true" : "false");
    }
  }
  const messages = {};  // channel -> warnings
  function setMessages(channel, list) {
    messages[channel] = list || [];
    const ul = $("messages");
    ul.textContent = "";
    for (const text of new Set(Object.values(messages).flat())) {
      const li = document.createElement("li");
      li.textContent = text;
      ul.appendChild(li);
    }
  }

  // ---- requests --------------------------------------------------------------------------

  async function api(path, body, signal) {
    const init = body === undefined ? { method: "GET", signal }
      : { method: "POST", headers: { "Content-Type": "application/json" },
          body: JSON.stringify(body), signal };
    const r = await fetch(path, init);
    const type = r.headers.get("content-type") || "";
    const doc = type.includes("json") ? await r.json() : await r.blob();
    return { ok: r.ok, status: r.status, doc, headers: r.headers };
  }
  function detailOf(res) {
    if (res.doc && Array.isArray(res.doc.detail)) return res.doc.detail;
    return [{ field: "body", msg: `the server answered ${res.status}` }];
  }
  const nextFrame = () => new Promise((resolve) => requestAnimationFrame(() => resolve()));

  // Latest wins: one request in flight; the inputs made meanwhile go in the next one.
  class Channel {
    constructor(send) { this.send = send; this.busy = false; this.times = []; }
    request(times = [performance.now()]) {
      this.times.push(...times);
      if (!this.busy) this.go();
    }
    async go() {
      this.busy = true;
      const times = this.times;
      this.times = [];
      try { await this.send(times); } catch (e) { setErrors("page", [{ field: "body", msg: String(e) }]); }
      this.busy = false;
      if (this.times.length) this.go();
    }
  }

  function common() {
    const b = {};
    if (state.vehicleId) b.vehicle = state.vehicleId;
    return b;
  }
  function simBody() {
    const b = { ...common(), speed: typed("speed"), kp: typed("kp"), yaw_rate_gain: typed("yaw_rate_gain"),
                plant: $("plant").value, actuator: $("actuator").value, target_deg: typed("target_deg"),
                duration: typed("duration"), step: typed("step") };
    if ($("digital").checked) b.sample_rate = typed("sample_rate");
    if (state.vehicle?.friction?.supported) b.friction = typed("friction");
    if (hasInnerLoop() && innerMode() !== "critical") b.inner_gain = innerMode() === "gain" ? typed("inner_gain") : state.innerKa;
    return b;
  }

  const simulate = new Channel(async (times) => {
    if (hasInnerLoop() && (innerMode() === "damping" || innerMode() === "bandwidth") && state.innerKa === null) {
      document.querySelector(".plots").classList.add("stale");
      return;  // the target has no gain yet (its message is shown beside it)
    }
    const res = await api("/simulate", simBody());
    tuner.simulations += 1;
    if (!res.ok) {
      setErrors("simulate", detailOf(res));
      document.querySelector(".plots").classList.add("stale");
      $("run-note").textContent = "(the last valid run is shown)";
      return;
    }
    setErrors("simulate", []);
    setMessages("simulate", res.doc.warnings);
    document.querySelector(".plots").classList.remove("stale");
    state.run = res.doc;
    tuner.lastRun = res.doc;
    drawAll();
    showMetrics();
    await nextFrame();
    const now = performance.now();
    for (const t of times) tuner.latencies.push(now - t);
  });

  function boundBody() {
    return { ...common(), speed: typed("speed"), plant: $("plant").value, target_deg: typed("target_deg"),
             duration: typed("duration") };
  }
  const bound = new Channel(async () => {
    const res = await api("/bound", boundBody());
    if (!res.ok) {
      setErrors("bound", detailOf(res));
      state.bound = null;
      $("bound").textContent = "no bound for these inputs";
    } else {
      setErrors("bound", []);
      setMessages("bound", res.doc.warnings);
      state.bound = res.doc;
      tuner.lastBound = res.doc;
    }
    showBound();
    drawAll();
  });

  function innerBody() {
    const b = common();
    const mode = innerMode();
    if (mode === "gain") b.inner_gain = typed("inner_gain");
    if (mode === "damping") b.inner_damping = typed("inner-target");
    if (mode === "bandwidth") b.inner_bandwidth = typed("inner-target");
    return b;
  }
  const inner = new Channel(async (times) => {
    const mode = innerMode();
    const res = await api("/inner-loop", innerBody());
    if (!res.ok) {
      setErrors("inner", detailOf(res));
      if (mode === "damping" || mode === "bandwidth") state.innerKa = null;
      $("inner-info").textContent = "";
      simulate.request(times);
      return;
    }
    setErrors("inner", []);
    const d = res.doc;
    state.innerDoc = d;
    if (mode !== "gain") {
      state.innerKa = mode === "critical" ? null : d.inner_gain;
      $("inner_gain").value = fmt(d.inner_gain, 6);
      syncSlider("inner_gain");
    }
    $("inner-info").textContent =
      `inner loop: Ka = ${fmt(d.inner_gain)} V/rad (${d.inner_gain_rule}); stable for ` +
      `Ka < ${fmt(d.stable_range[1])} V/rad; damping ${fmt(d.damping, 3)}, bandwidth ` +
      `${fmt(d.bandwidth)} rad/s, margins ${fmt(d.gain_margin_db, 3)} dB / ${fmt(d.phase_margin_deg, 3)}°`;
    if (mode !== "gain") simulate.request(times);
  });

  // ---- plotting --------------------------------------------------------------------------

  function niceTicks(lo, hi, n) {
    const span = hi - lo;
    const raw = span / n;
    const mag = 10 ** Math.floor(Math.log10(raw));
    const r = raw / mag;
    const step = (r >= 7.5 ? 10 : r >= 3.5 ? 5 : r >= 1.5 ? 2 : 1) * mag;
    const out = [];
    for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
    return out;
  }
  function extent(series, hlines, axis) {
    let lo = Infinity, hi = -Infinity;
    for (const s of series) {
      if ((s.axis || "left") !== axis) continue;
      for (const y of s.y) if (y !== null && Number.isFinite(y)) { if (y < lo) lo = y; if (y > hi) hi = y; }
    }
    for (const h of hlines) if ((h.axis || "left") === axis && h.include) { lo = Math.min(lo, h.y); hi = Math.max(hi, h.y); }
    if (!Number.isFinite(lo)) return null;
    if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) { lo -= 1; hi += 1; }
    const pad = 0.06 * (hi - lo);
    return [lo - pad, hi + pad];
  }
  function drawPlot(canvas, cfg) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (w === 0 || h === 0) return;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "alphabetic";
    const right = cfg.series.some((s) => s.axis === "right");
    const m = { l: 50, r: right ? 50 : 12, t: 30, b: 30 };
    const pw = w - m.l - m.r, ph = h - m.t - m.b;
    // legend (wrapping), units in every label
    let lx = m.l, ly = 12;
    const shown = (hl) => hl.label && (hl.include || hl.always);
    tuner.plots[canvas.id] = {
      xlabel: cfg.xlabel, ylabel: cfg.ylabel, y2label: right ? cfg.y2label : null,
      legend: [...cfg.series, ...cfg.hlines.filter(shown)].map((s) => s.label),
      message: cfg.message || null,
    };
    for (const s of [...cfg.series, ...cfg.hlines.filter(shown)]) {
      const text = s.label;
      const tw = ctx.measureText(text).width + 26;
      if (lx + tw > w - 4) { lx = m.l; ly += 13; }
      ctx.strokeStyle = s.color; ctx.lineWidth = 2; ctx.setLineDash(s.dash || []);
      ctx.beginPath(); ctx.moveTo(lx, ly - 3); ctx.lineTo(lx + 18, ly - 3); ctx.stroke();
      ctx.setLineDash([]); ctx.fillStyle = "#1b1f24"; ctx.textBaseline = "middle";
      ctx.fillText(text, lx + 21, ly - 3);
      lx += tw + 6;
    }
    if (cfg.message) {
      ctx.fillStyle = "#5b636e"; ctx.textAlign = "center";
      ctx.fillText(cfg.message, m.l + pw / 2, m.t + ph / 2);
      ctx.textAlign = "left";
    }
    const xr = [0, cfg.xmax];
    const X = (x) => m.l + (x - xr[0]) / (xr[1] - xr[0]) * pw;
    const axes = {};
    for (const side of right ? ["left", "right"] : ["left"]) {
      const e = extent(cfg.series, cfg.hlines, side);
      if (e) axes[side] = { lo: e[0], hi: e[1], Y: (y) => m.t + (e[1] - y) / (e[1] - e[0]) * ph };
    }
    // grid and ticks
    ctx.strokeStyle = "#e6e9ed"; ctx.lineWidth = 1; ctx.fillStyle = "#3b424b";
    ctx.textBaseline = "top"; ctx.textAlign = "center";
    for (const t of niceTicks(xr[0], xr[1], Math.max(3, Math.floor(pw / 70)))) {
      ctx.beginPath(); ctx.moveTo(X(t), m.t); ctx.lineTo(X(t), m.t + ph); ctx.stroke();
      ctx.fillText(String(t), X(t), m.t + ph + 3);
    }
    ctx.textBaseline = "middle";
    for (const [side, a] of Object.entries(axes)) {
      ctx.textAlign = side === "left" ? "right" : "left";
      for (const t of niceTicks(a.lo, a.hi, Math.max(3, Math.floor(ph / 40)))) {
        if (side === "left") { ctx.beginPath(); ctx.moveTo(m.l, a.Y(t)); ctx.lineTo(m.l + pw, a.Y(t)); ctx.stroke(); }
        ctx.fillText(String(t), side === "left" ? m.l - 4 : m.l + pw + 4, a.Y(t));
      }
    }
    ctx.strokeStyle = "#8a929c"; ctx.strokeRect(m.l, m.t, pw, ph);
    // axis labels
    ctx.fillStyle = "#1b1f24"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
    ctx.fillText(cfg.xlabel, m.l + pw / 2, h - 1);
    const vlabel = (text, x) => { ctx.save(); ctx.translate(x, m.t + ph / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "top"; ctx.fillText(text, 0, 0); ctx.restore(); };
    vlabel(cfg.ylabel, 1);
    if (right) { ctx.save(); ctx.translate(w - 1, m.t + ph / 2); ctx.rotate(Math.PI / 2); ctx.textBaseline = "top"; ctx.fillText(cfg.y2label, 0, 0); ctx.restore(); }
    // data, clipped to the plot area
    ctx.save();
    ctx.beginPath(); ctx.rect(m.l, m.t, pw, ph); ctx.clip();
    for (const hl of cfg.hlines) {
      const a = axes[hl.axis || "left"];
      if (!a || hl.y < a.lo || hl.y > a.hi) continue;
      ctx.strokeStyle = hl.color; ctx.lineWidth = 1; ctx.setLineDash(hl.dash || [5, 4]);
      ctx.beginPath(); ctx.moveTo(m.l, a.Y(hl.y)); ctx.lineTo(m.l + pw, a.Y(hl.y)); ctx.stroke();
    }
    for (const s of cfg.series) {
      const a = axes[s.axis || "left"];
      if (!a) continue;
      ctx.strokeStyle = s.color; ctx.lineWidth = s.width || 1.5; ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < s.x.length; i++) {
        const y = s.y[i];
        if (y === null || !Number.isFinite(y)) { pen = false; continue; }
        const px = X(s.x[i]), py = a.Y(y);
        if (pen) ctx.lineTo(px, py); else { ctx.moveTo(px, py); pen = true; }
      }
      ctx.stroke();
    }
    ctx.restore();
    ctx.setLineDash([]);
  }

  const scaled = (a, k) => (a ? a.map((v) => (v === null ? null : v * k)) : null);
  const peakAbs = (a) => (a ? a.reduce((p, v) => (v !== null && Math.abs(v) > p ? Math.abs(v) : p), 0) : 0);

  function drawAll() {
    const run = state.run;
    if (!run || !state.vehicle) return;
    const s = run.signals, t = s.time;
    const id = state.vehicle.identification;
    const xmax = t[t.length - 1] || 1;
    const b = state.bound && state.bound.trajectory && boundFits(state.bound, run) ? state.bound : null;
    const bt = b ? b.trajectory.time : null;
    const heading = { xlabel: "time [s]", ylabel: "heading [°]", xmax, hlines: [], series: [
      { label: "reference [°]", x: t, y: scaled(s.reference, 1 / DEG), color: "#8a929c", dash: [6, 4] },
      { label: "heading [°]", x: t, y: scaled(s.heading, 1 / DEG), color: "#1f5fbf", width: 2 },
    ] };
    if (b) heading.series.push({ label: "time-optimal [°]", x: bt, y: scaled(b.trajectory.heading, 1 / DEG), color: "#d9822b", dash: [2, 3] });
    drawPlot($("plot-heading"), heading);

    const dmax = id.steering_limit / DEG, rmax = id.max_steering_rate / DEG;
    const delta = scaled(s.steering_angle, 1 / DEG), rate = scaled(s.steering_rate, 1 / DEG);
    const steering = { xlabel: "time [s]", ylabel: "steering angle δ [°]", y2label: "steering rate [°/s]", xmax, series: [
      { label: "angle δ [°]", x: t, y: delta, color: "#1f5fbf", width: 2 },
      { label: "rate dδ/dt [°/s]", x: t, y: rate, color: "#c0392b", axis: "right" },
    ], hlines: [
      { y: dmax, color: "#1f5fbf", include: peakAbs(delta) > 0.6 * dmax, label: `±${fmt(dmax)}° angle limit` },
      { y: -dmax, color: "#1f5fbf", include: peakAbs(delta) > 0.6 * dmax },
      { y: rmax, axis: "right", color: "#c0392b", include: peakAbs(rate) > 0.6 * rmax, label: `±${fmt(rmax)}°/s rate limit` },
      { y: -rmax, axis: "right", color: "#c0392b", include: peakAbs(rate) > 0.6 * rmax },
    ] };
    if (b) steering.series.push({ label: "time-optimal δ [°]", x: bt, y: scaled(b.trajectory.steering_angle, 1 / DEG), color: "#d9822b", dash: [2, 3] });
    drawPlot($("plot-steering"), steering);

    const vmax = id.voltage_limit;
    const motor = s.motor_voltage
      ? { xlabel: "time [s]", ylabel: "motor voltage [V]", y2label: "motor current [A]", xmax, series: [
          { label: "voltage [V]", x: t, y: s.motor_voltage, color: "#1f5fbf", width: 2 },
          { label: "current [A]", x: t, y: s.motor_current, color: "#c0392b", axis: "right" },
        ], hlines: [
          { y: vmax, color: "#1f5fbf", include: true, label: `±${fmt(vmax)} V limit` },
          { y: -vmax, color: "#1f5fbf", include: true },
        ] }
      : { xlabel: "time [s]", ylabel: "motor voltage [V]", xmax, series: [], hlines: [],
          message: "no motor: the ideal actuator's wheel follows the command at once" };
    drawPlot($("plot-motor"), motor);

    const mu = state.vehicle.friction.value ?? (typeof typed("friction") === "number" ? typed("friction") : state.vehicle.friction.reference);
    const mug = mu * state.vehicle.gravity;
    drawPlot($("plot-lateral"), { xlabel: "time [s]", ylabel: "lateral acceleration [m/s²]", xmax, series: [
      { label: "lateral acceleration a_y [m/s²]", x: t, y: s.lateral_acceleration, color: "#1f5fbf", width: 2 },
    ], hlines: [
      { y: mug, color: "#c0392b", include: true, label: `±μ g = ±${fmt(mug, 3)} m/s² (μ = ${fmt(mu, 3)})` },
      { y: -mug, color: "#c0392b", include: true },
    ] });
    tuner.redraws += 1;
  }

  // ---- tables ----------------------------------------------------------------------------

  function showMetrics() {
    const r = state.run;
    const f = (x, k = 1, d = 4) => (x === null || x === undefined ? "n/a" : fmt(x / k, d));
    const rows = [
      ["rise time (10–90 %)", f(r.rise_time), "s"],
      [`settling time (${fmt(r.band * 100)} % band, ${r.convention})`, f(r.settling_time), "s"],
      ["overshoot", f(r.overshoot_percent, 1, 3), "%"],
      ["steady-state error", f(r.steady_state_error, DEG), "°"],
      ["peak steering angle", f(r.peak_steering_angle, DEG), "°"],
      ["peak steering rate", r.peak_steering_rate === null && r.stable ? "jump" : f(r.peak_steering_rate, DEG), "°/s"],
      ["peak |voltage|", f(r.peak_voltage), "V"],
      ["time at the voltage limit", f(r.voltage_saturated_fraction, 0.01, 3), "% of the run"],
      ["time at the steering limit", f(r.steering_saturated_fraction, 0.01, 3), "% of the run"],
      ["peak current", f(r.peak_current), "A"],
      ["peak lateral acceleration", f(r.peak_lateral_acceleration), "m/s²"],
      ["IAE", f(r.iae, DEG), "° s"],
      ["stable / settled", `${r.stable ? "yes" : "NO"} / ${r.settled ? "yes" : "NO"}`, r.reason || ""],
    ];
    const body = $("metrics").tBodies[0];
    body.textContent = "";
    for (const [a, b, c] of rows) {
      const tr = body.insertRow();
      tr.insertCell().textContent = a;
      const v = tr.insertCell(); v.textContent = b; v.className = "v";
      const u = tr.insertCell(); u.textContent = c; u.className = "u";
    }
    const sig = r.signals;
    const sem = r.inputs.sample_rate ? `digital at ${fmt(r.inputs.sample_rate)} Hz` : "continuous";
    $("run-note").textContent = `(${r.plant} plant, ${r.actuator} actuator, ${sem}; ${sig.samples} samples, plotted as ${sig.rows} rows)`;
    showBound();
  }

  function showBound() {
    const el = $("bound");
    el.textContent = "";
    const b = state.bound;
    const p = (text) => { const x = document.createElement("p"); x.textContent = text; el.appendChild(x); };
    if (!b) { p("no bound for these inputs"); return; }
    if (!b.feasible) { p(b.binding.text); return; }
    p(`T* = ${fmt(b.time)} s: the shortest settling time (${fmt(b.band * 100)} % band, kept to ` +
      `the end of ${fmt(b.horizon)} s) of any controller on the ${b.plant} plant with these limits.`);
    const r = state.run;
    if (r && boundFits(b, r)) {
      p(r.settling_time !== null && r.settled
        ? `This run settles in ${fmt(r.settling_time)} s = ${fmt(r.settling_time / b.time, 3)} × T*.`
        : "This run does not settle within the run.");
    }
    p(`Binds: ${b.binding.text}.`);
  }

  // ---- the vehicle -----------------------------------------------------------------------

  function fillSelect(sel, items) {
    const keep = sel.value;
    sel.textContent = "";
    for (const it of items) {
      const o = document.createElement("option");
      o.value = it.name; o.textContent = it.name; o.title = it.description || "";
      sel.appendChild(o);
    }
    if (items.some((it) => it.name === keep)) sel.value = keep;
  }
  function setVehicle(doc) {
    state.vehicle = doc;
    state.vehicleId = doc.id;
    $("vehicle-source").textContent = doc.source + (doc.uploaded ? " (uploaded)" : "");
    $("vehicle-reset").hidden = !doc.uploaded;
    fillSelect($("plant"), doc.plants);
    fillSelect($("actuator"), doc.actuators);
    const fr = doc.friction;
    $("friction").disabled = !fr.supported;
    if (!fr.supported || fr.value !== null) $("friction").value = fmt(fr.reference, 3);
    $("friction-note").textContent = fr.note;
    updateInnerControls();
    inner.request();
    bound.request();
    simulate.request();
  }

  function updateInnerControls() {
    const mode = innerMode();
    const loop = hasInnerLoop();
    $("inner-mode").disabled = !loop;
    $("inner-target-row").hidden = !(mode === "damping" || mode === "bandwidth");
    $("inner-target-label").textContent = mode === "bandwidth" ? "bandwidth [rad/s]" : "damping ζ [-]";
    const editable = loop && mode === "gain";
    $("inner_gain").disabled = !editable;
    $("inner_gain-slider").disabled = !editable;
    if (mode === "critical" && state.vehicle) {
      $("inner_gain").value = fmt(state.vehicle.inner_gain_critical, 6);
      syncSlider("inner_gain");
    }
    if (!loop) $("inner-info").textContent = "the ideal actuator has no inner loop";
  }

  // ---- wiring ------------------------------------------------------------------------------

  const BOUND_INPUTS = new Set(["speed", "plant", "target_deg", "duration"]);
  function changed(name) {
    const t = [performance.now()];
    if (BOUND_INPUTS.has(name)) bound.request(t);
    if (name === "inner_gain") inner.request([]);
    simulate.request(t);
  }
  for (const name of Object.keys(SLIDERS)) {
    const slider = $(name + "-slider"), field = $(name);
    slider.addEventListener("input", () => {
      field.value = fmt(SLIDERS[name].from(Number(slider.value)));
      changed(name);
    });
    field.addEventListener("input", () => { syncSlider(name); changed(name); });
  }
  for (const id of ["target_deg", "duration", "step", "sample_rate", "friction"]) {
    $(id).addEventListener("input", () => changed(id));
  }
  for (const id of ["plant", "actuator"]) {
    $(id).addEventListener("change", () => { updateInnerControls(); changed(id); });
  }
  $("digital").addEventListener("change", () => {
    $("sample_rate").disabled = !$("digital").checked;
    if (!$("digital").checked) setErrors("simulate", []);
    changed("sample_rate");
  });
  $("inner-mode").addEventListener("change", () => {
    const mode = innerMode();
    if (mode === "damping") $("inner-target").value = "1";
    if (mode === "bandwidth") $("inner-target").value = "50";
    setErrors("inner", []);
    updateInnerControls();
    if (mode === "gain" || mode === "critical") { state.innerKa = null; changed("inner_gain"); }
    else inner.request();
  });
  $("inner-target").addEventListener("input", () => inner.request());

  // design, cancelled by a second click (the server stops the design when the request goes)
  let designing = null;
  $("design").addEventListener("click", async () => {
    if (designing) { designing.abort(); return; }
    designing = new AbortController();
    const button = $("design");
    button.textContent = "cancel the design";
    const v = typed("speed");
    $("design-status").textContent = `designing at ${v} m/s … (the first design after the server starts loads the batch engine: a few seconds)`;
    const body = { ...common(), speeds: [v], overshoot: typed("overshoot"), structure: $("structure").value,
                   plant: $("plant").value };
    const mode = innerMode();
    if (mode === "gain") body.inner_gain = typed("inner_gain");
    if (mode === "damping") body.inner_damping = typed("inner-target");
    if (mode === "bandwidth") body.inner_bandwidth = typed("inner-target");
    try {
      const res = await api("/design", body, designing.signal);
      if (!res.ok) {
        setErrors("design", detailOf(res));
        $("design-status").textContent = "no design: " + detailOf(res).map((e) => e.msg).join("; ");
        return;
      }
      setErrors("design", []);
      const d = res.doc.designs[0];
      tuner.designs += 1;
      tuner.lastDesign = res.doc;
      setMessages("design", res.doc.warnings);
      $("kp").value = fmt(d.kp, 6); syncSlider("kp");
      $("yaw_rate_gain").value = fmt(d.yaw_rate_gain, 6); syncSlider("yaw_rate_gain");
      const ratio = d.bound_ratio ? ` = ${fmt(d.bound_ratio, 4)} × the bound ${fmt(d.time_optimal_bound)} s` : "";
      $("design-status").textContent =
        `design at ${fmt(d.speed)} m/s (${d.structure}): Kp ${fmt(d.kp)}, Kr ${fmt(d.yaw_rate_gain)} s, ` +
        `Ka ${fmt(d.inner_gain)} V/rad; settling ${fmt(d.settling_time)} s${ratio}, overshoot ` +
        `${fmt(d.overshoot_percent, 3)} % — ${d.meets_spec ? "meets the spec" : "misses the spec: " + d.note}`;
      changed("kp");
    } catch (e) {
      $("design-status").textContent = e.name === "AbortError" ? "design cancelled" : String(e);
    } finally {
      designing = null;
      button.textContent = "design for this speed";
    }
  });

  async function download(path, body, fallback) {
    const res = await api(path, body);
    if (!res.ok) { setErrors("download", detailOf(res)); return; }
    setErrors("download", []);
    const cd = res.headers.get("content-disposition") || "";
    const name = (cd.match(/filename="([^"]+)"/) || [])[1] || fallback;
    const a = document.createElement("a");
    a.href = URL.createObjectURL(res.doc);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 2000);
  }
  $("download-csv").addEventListener("click", () => download("/simulate.csv", simBody(), "run.csv"));
  $("download-gains").addEventListener("click", () => {
    const b = { ...common(), speed: typed("speed"), kp: typed("kp"), yaw_rate_gain: typed("yaw_rate_gain"),
                plant: $("plant").value, overshoot: typed("overshoot") };
    if (hasInnerLoop() && innerMode() !== "critical") b.inner_gain = innerMode() === "gain" ? typed("inner_gain") : state.innerKa;
    download("/gains.toml", b, "gains.toml");
  });

  $("upload").addEventListener("change", async (ev) => {
    const file = ev.target.files[0];
    ev.target.value = "";
    if (!file) return;
    const text = await file.text();
    const res = await api("/vehicle", { name: file.name, text });
    tuner.uploads += 1;
    if (!res.ok) { setErrors("upload", detailOf(res)); return; }
    setErrors("upload", []);
    setMessages("upload", res.doc.warnings);
    setVehicle(res.doc);
  });
  $("vehicle-reset").addEventListener("click", async () => {
    const res = await api("/vehicle");
    if (res.ok) setVehicle(res.doc);
  });

  new ResizeObserver(() => drawAll()).observe(document.querySelector(".plots"));

  async function start() {
    for (const name of Object.keys(SLIDERS)) syncSlider(name);
    const res = await api("/vehicle");
    if (!res.ok) { setErrors("page", detailOf(res)); return; }
    setVehicle(res.doc);
    while (!state.run && tuner.simulations === 0) await new Promise((r) => setTimeout(r, 20));
    tuner.ready = true;
  }
  start();
})();
