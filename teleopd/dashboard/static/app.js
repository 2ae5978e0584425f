// teleopd dashboard: one WebSocket in, canvases out. No libraries; everything here ships in the package.
"use strict";

const $ = (id) => document.getElementById(id);
const COLORS = ["#4e9cff", "#f0b340", "#3ecf8e", "#f06060", "#c77dff", "#5fd4d4", "#ff8fb1", "#b5b5b5"];
const BONES = [
  ["head", "shoulder_center"], ["shoulder_center", "spine"], ["spine", "hip_center"],
  ["shoulder_center", "shoulder_left"], ["shoulder_left", "elbow_left"], ["elbow_left", "wrist_left"], ["wrist_left", "hand_left"],
  ["shoulder_center", "shoulder_right"], ["shoulder_right", "elbow_right"], ["elbow_right", "wrist_right"], ["wrist_right", "hand_right"],
  ["hip_center", "hip_left"], ["hip_left", "knee_left"], ["knee_left", "ankle_left"], ["ankle_left", "foot_left"],
  ["hip_center", "hip_right"], ["hip_right", "knee_right"], ["knee_right", "ankle_right"], ["ankle_right", "foot_right"],
];

// State the page draws from, and counters the tests (and curious operators) can read.
const teleop = (window.teleop = { counts: {}, last: {}, model: null, alive: {}, gestures: [], fk: null });

// ---------- small helpers ----------

function fmt(x, digits = 3) {
  return typeof x === "number" ? x.toFixed(digits) : x === undefined || x === null ? "–" : String(x);
}

function b64bytes(text) {
  const bin = atob(text);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

function grayCanvas(w, h, bytes) {
  const c = document.createElement("canvas");
  c.width = w;
  c.height = h;
  const ctx = c.getContext("2d");
  const img = ctx.createImageData(w, h);
  for (let i = 0; i < w * h; i++) {
    const v = bytes[i];
    img.data[4 * i] = v;
    img.data[4 * i + 1] = v;
    img.data[4 * i + 2] = v;
    img.data[4 * i + 3] = 255;
  }
  ctx.putImageData(img, 0, 0);
  return c;
}

// A scrolling time plot: series of (t, value) over the last `span` seconds.
class Plot {
  constructor(canvas, { span = 20, min = null, max = null, legend = null } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.span = span;
    this.fixed = [min, max];
    this.series = new Map();
    this.legend = legend;
  }
  push(name, t, value) {
    if (typeof value !== "number" || !isFinite(value)) return;
    if (!this.series.has(name)) {
      this.series.set(name, { color: COLORS[this.series.size % COLORS.length], points: [] });
      if (this.legend) {
        this.legend.innerHTML = [...this.series].map(([n, s]) => `<span style="color:${s.color}">■ ${n}</span>`).join("");
      }
    }
    const pts = this.series.get(name).points;
    pts.push([t, value]);
    while (pts.length && pts[0][0] < t - this.span) pts.shift();
    dirty.add(this);
  }
  draw() {
    const { ctx, canvas } = this;
    const W = canvas.width, H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    let tmax = -Infinity, lo = Infinity, hi = -Infinity;
    for (const s of this.series.values()) {
      for (const [t, v] of s.points) { tmax = Math.max(tmax, t); lo = Math.min(lo, v); hi = Math.max(hi, v); }
    }
    if (!isFinite(tmax)) return;
    if (this.fixed[0] !== null) lo = this.fixed[0];
    if (this.fixed[1] !== null) hi = this.fixed[1];
    if (hi - lo < 1e-9) { hi += 0.5; lo -= 0.5; }
    const pad = 18;
    const x = (t) => pad + ((t - (tmax - this.span)) / this.span) * (W - pad - 4);
    const y = (v) => H - 12 - ((v - lo) / (hi - lo)) * (H - 20);
    ctx.strokeStyle = "#333"; ctx.fillStyle = "#777"; ctx.font = "10px sans-serif"; ctx.lineWidth = 1;
    for (const v of [lo, (lo + hi) / 2, hi]) {
      ctx.beginPath(); ctx.moveTo(pad, y(v)); ctx.lineTo(W, y(v)); ctx.stroke();
      ctx.fillText(Math.abs(v) >= 100 ? v.toFixed(0) : v.toFixed(2), 0, y(v) + 3);
    }
    ctx.lineWidth = 1.5;
    for (const s of this.series.values()) {
      ctx.strokeStyle = s.color;
      ctx.beginPath();
      s.points.forEach(([t, v], i) => (i ? ctx.lineTo(x(t), y(v)) : ctx.moveTo(x(t), y(v))));
      ctx.stroke();
    }
  }
}

const dirty = new Set();
function frame() {
  for (const thing of dirty) thing.draw();
  dirty.clear();
  requestAnimationFrame(frame);
}
const now = () => performance.now() / 1000;

// ---------- depth + skeleton + hand box ----------

const depthView = {
  canvas: $("depth"), image: null, src: [640, 480],
  draw() {
    const ctx = this.canvas.getContext("2d");
    const W = this.canvas.width, H = this.canvas.height;
    ctx.imageSmoothingEnabled = false;
    ctx.fillStyle = "#000"; ctx.fillRect(0, 0, W, H);
    if (this.image) ctx.drawImage(this.image, 0, 0, W, H);
    const sx = W / this.src[0], sy = H / this.src[1];
    const sk = teleop.last.skeleton;
    if (sk) {
      sk.bodies.forEach((b, i) => {
        const uv = b.uv;
        ctx.strokeStyle = COLORS[i % COLORS.length]; ctx.lineWidth = 2;
        for (const [a, c] of BONES) {
          if (!uv[a] || !uv[c]) continue;
          ctx.beginPath(); ctx.moveTo(uv[a][0] * sx, uv[a][1] * sy); ctx.lineTo(uv[c][0] * sx, uv[c][1] * sy); ctx.stroke();
        }
        ctx.fillStyle = "#fff";
        for (const p of Object.values(uv)) if (p) ctx.fillRect(p[0] * sx - 1.5, p[1] * sy - 1.5, 3, 3);
      });
    }
    const hand = teleop.last.hand;
    if (hand && hand.box) {
      const [u0, v0, u1, v1] = hand.box;
      ctx.strokeStyle = hand.filtered === "closed" ? "#f0b340" : "#3ecf8e"; ctx.lineWidth = 2;
      ctx.strokeRect(u0 * sx, v0 * sy, (u1 - u0) * sx, (v1 - v0) * sy);
    }
  },
};

// ---------- the arm: URDF tree, forward kinematics, projection ----------

function matMul(a, b) {
  const o = new Array(16).fill(0);
  for (let r = 0; r < 4; r++) for (let c = 0; c < 4; c++) for (let k = 0; k < 4; k++) o[4 * r + c] += a[4 * r + k] * b[4 * k + c];
  return o;
}
function fromRpyXyz([r, p, y], [x, yy, z]) {
  const cr = Math.cos(r), sr = Math.sin(r), cp = Math.cos(p), sp = Math.sin(p), cy = Math.cos(y), sy = Math.sin(y);
  // URDF: R = Rz(yaw) · Ry(pitch) · Rx(roll)
  return [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, x,
          sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, yy,
          -sp, cp * sr, cp * cr, z,
          0, 0, 0, 1];
}
function axisAngle([ax, ay, az], q) {
  const n = Math.hypot(ax, ay, az) || 1;
  const x = ax / n, y = ay / n, z = az / n, c = Math.cos(q), s = Math.sin(q), t = 1 - c;
  return [t * x * x + c, t * x * y - s * z, t * x * z + s * y, 0,
          t * x * y + s * z, t * y * y + c, t * y * z - s * x, 0,
          t * x * z - s * y, t * y * z + s * x, t * z * z + c, 0,
          0, 0, 0, 1];
}

// World pose (4×4, row-major) of every link at joint values `q` (name → value; missing joints at 0).
function forwardKinematics(model, q) {
  const poses = { [model.root]: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1] };
  const value = (j) => (j.mimic ? (q[j.mimic.joint] || 0) * j.mimic.multiplier + j.mimic.offset : q[j.name] || 0);
  for (const j of model.joints) {
    let t = matMul(poses[j.parent], fromRpyXyz(j.rpy, j.xyz));
    if (j.type === "revolute" || j.type === "continuous") t = matMul(t, axisAngle(j.axis, value(j)));
    else if (j.type === "prismatic") {
      const v = value(j), n = Math.hypot(...j.axis) || 1;
      t = matMul(t, [1, 0, 0, (j.axis[0] / n) * v, 0, 1, 0, (j.axis[1] / n) * v, 0, 0, 1, (j.axis[2] / n) * v, 0, 0, 0, 1]);
    }
    poses[j.child] = t;
  }
  return poses;
}
teleop.fk = (names, positions) => {
  const q = {};
  names.forEach((n, i) => (q[n] = positions[i]));
  const poses = forwardKinematics(teleop.model, q);
  const out = {};
  for (const [link, t] of Object.entries(poses)) out[link] = [t[3], t[7], t[11]];
  return out;
};

const armView = {
  canvas: $("arm"), az: -0.9, el: 0.35, scale: null,
  project([x, y, z]) {
    const W = this.canvas.width, H = this.canvas.height;
    const ca = Math.cos(this.az), sa = Math.sin(this.az), ce = Math.cos(this.el), se = Math.sin(this.el);
    const right = -sa * x + ca * y;
    const up = -se * ca * x - se * sa * y + ce * z;
    return [W / 2 + right * this.scale, H * 0.88 - up * this.scale];
  },
  draw() {
    const ctx = this.canvas.getContext("2d");
    const W = this.canvas.width, H = this.canvas.height;
    ctx.clearRect(0, 0, W, H);
    const model = teleop.model;
    if (!model) return;
    const cmd = teleop.last.joints;
    const q = {};
    if (cmd) cmd.names.forEach((n, i) => (q[n] = cmd.positions[i]));
    const poses = forwardKinematics(model, q);
    if (this.scale === null) {
      // Fit the zero pose: its reach bounds every pose.
      const zero = forwardKinematics(model, {});
      const reach = Math.max(0.2, ...Object.values(zero).map((t) => Math.hypot(t[3], t[7], t[11])));
      this.scale = (Math.min(W, H) * 0.75) / reach;
    }
    // Ground grid, 10 cm.
    ctx.strokeStyle = "#2a2d35"; ctx.lineWidth = 1;
    for (let i = -5; i <= 5; i++) {
      const a = this.project([i / 10, -0.5, 0]), b = this.project([i / 10, 0.5, 0]);
      const c = this.project([-0.5, i / 10, 0]), d = this.project([0.5, i / 10, 0]);
      ctx.beginPath(); ctx.moveTo(...a); ctx.lineTo(...b); ctx.moveTo(...c); ctx.lineTo(...d); ctx.stroke();
    }
    // Base axes: x red, y green, z blue.
    [[1, 0, 0, "#f06060"], [0, 1, 0, "#3ecf8e"], [0, 0, 1, "#4e9cff"]].forEach(([x, y, z, col]) => {
      const o = this.project([0, 0, 0]), e = this.project([x * 0.1, y * 0.1, z * 0.1]);
      ctx.strokeStyle = col; ctx.beginPath(); ctx.moveTo(...o); ctx.lineTo(...e); ctx.stroke();
    });
    // Links: parent origin → child origin.
    ctx.lineCap = "round";
    for (const j of model.joints) {
      const a = this.project([poses[j.parent][3], poses[j.parent][7], poses[j.parent][11]]);
      const b = this.project([poses[j.child][3], poses[j.child][7], poses[j.child][11]]);
      ctx.strokeStyle = j.type === "fixed" ? "#8a90a0" : "#c8ccd6"; ctx.lineWidth = j.type === "prismatic" ? 3 : 7;
      ctx.beginPath(); ctx.moveTo(...a); ctx.lineTo(...b); ctx.stroke();
      if (j.type !== "fixed") { ctx.fillStyle = "#f0b340"; ctx.beginPath(); ctx.arc(...a, 4, 0, 2 * Math.PI); ctx.fill(); }
    }
    const meas = teleop.last.robot_state;
    if (meas) {  // the measured arm, dashed over the commanded one
      const qm = {};
      meas.names.forEach((n, i) => (qm[n] = meas.positions[i]));
      const mp = forwardKinematics(model, qm);
      ctx.strokeStyle = meas.state === "ok" ? "#3ecf8e" : "#f06060"; ctx.lineWidth = 2; ctx.setLineDash([4, 3]);
      for (const j of model.joints) {
        const a = this.project([mp[j.parent][3], mp[j.parent][7], mp[j.parent][11]]);
        const b = this.project([mp[j.child][3], mp[j.child][7], mp[j.child][11]]);
        ctx.beginPath(); ctx.moveTo(...a); ctx.lineTo(...b); ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    const tip = poses.tool0 || poses[model.joints[model.joints.length - 1].child];
    const tipPx = this.project([tip[3], tip[7], tip[11]]);
    ctx.fillStyle = "#4e9cff"; ctx.beginPath(); ctx.arc(...tipPx, 4, 0, 2 * Math.PI); ctx.fill();
    if (cmd && cmd.target) {
      const t = this.project(cmd.target);
      ctx.strokeStyle = cmd.reachable ? "#3ecf8e" : "#f06060"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(t[0] - 6, t[1] - 6); ctx.lineTo(t[0] + 6, t[1] + 6);
      ctx.moveTo(t[0] - 6, t[1] + 6); ctx.lineTo(t[0] + 6, t[1] - 6); ctx.stroke();
      ctx.setLineDash([3, 3]); ctx.beginPath(); ctx.moveTo(...tipPx); ctx.lineTo(...t); ctx.stroke(); ctx.setLineDash([]);
      const shadow = this.project([cmd.target[0], cmd.target[1], 0]);
      ctx.strokeStyle = "#555"; ctx.beginPath(); ctx.moveTo(...t); ctx.lineTo(...shadow); ctx.stroke();
    }
  },
};
armView.canvas.addEventListener("mousemove", (e) => {
  if (e.buttons !== 1) return;
  armView.az += e.movementX * 0.01;
  armView.el = Math.max(-1.4, Math.min(1.4, armView.el + e.movementY * 0.01));
  dirty.add(armView);
});

// Commanded beside measured, per joint, in degrees (the measured arm is also drawn, dashed, in the arm view).
function jointsTable() {
  const cmd = teleop.last.joints, meas = teleop.last.robot_state;
  if (!cmd) return;
  const measured = {};
  if (meas) meas.names.forEach((n, i) => (measured[n] = meas.positions[i]));
  const deg = (v) => (v * 180 / Math.PI).toFixed(1);
  const rows = cmd.names.map((n, i) => {
    const c = cmd.positions[i], q = measured[n];
    return `<tr><th>${n}</th><td>${deg(c)}°</td><td>${q === undefined ? "–" : deg(q) + "°"}</td>` +
      `<td>${q === undefined ? "" : "Δ " + deg(c - q) + "°"}</td></tr>`;
  });
  $("joints-table").innerHTML = "<tr><th></th><th>commanded</th><th>measured</th><th></th></tr>" + rows.join("");
}

// ---------- plots ----------

const pPlot = new Plot($("p-plot"), { min: 0, max: 1 });
const jointsPlot = new Plot($("joints-plot"), { legend: $("joints-legend") });
const latencyPlot = new Plot($("latency-plot"), { min: 0, legend: $("latency-legend") });

// ---------- message handlers ----------

function setState(el, value) {
  el.textContent = value ?? "–";
  el.className = value || "";
}

const handlers = {
  hello(m) {
    $("ids").textContent = `sensor ${m.sensor_id} · robot ${m.robot_id} · daemon ${m.daemon_id}`;
    teleop.target = m;
  },
  depth(m) {
    depthView.image = grayCanvas(m.w, m.h, b64bytes(m.img));
    depthView.src = [m.src_w, m.src_h];
    $("depth-info").textContent = `#${m.seq} · ${m.src_w}×${m.src_h} · ${(m.valid * 100).toFixed(0)}% valid · ${m.min_mm}–${m.max_mm} mm`;
    dirty.add(depthView);
  },
  skeleton(m) {
    depthView.src = [m.src_w, m.src_h];
    dirty.add(depthView);
  },
  hand(m) {
    setState($("hand-raw"), m.raw);
    setState($("hand-filtered"), m.filtered);
    $("hand-p").textContent = fmt(m.p_closed, 2);
    $("hand-info").textContent = `${m.hand} hand of body ${m.body_id} · #${m.seq}` +
      (m.depth_m ? ` · ${m.depth_m.toFixed(2)} m` : "") + (m.reason ? ` · ${m.reason}` : "");
    pPlot.push("p_closed", now(), m.p_closed);
    dirty.add(depthView);
  },
  hand_crop(m) {
    const c = $("crop"), ctx = c.getContext("2d");
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(grayCanvas(m.w, m.h, b64bytes(m.img)), 0, 0, c.width, c.height);
  },
  gesture(m) {
    $("gesture-label").textContent = m.label;
    const li = document.createElement("li");
    const t = new Date(m.stamp_ns / 1e6).toLocaleTimeString();
    li.textContent = `${t} ${m.label} (${(m.confidence * 100).toFixed(0)}%)` + (m.action && m.action !== "none" ? ` → ${m.action}` : "");
    const log = $("gesture-log");
    log.prepend(li);
    while (log.children.length > 50) log.lastChild.remove();
    teleop.gestures.push(m.label);
  },
  joints(m) {
    const t = now();
    m.names.forEach((n, i) => jointsPlot.push(n, t, m.positions[i]));
    // Latency only for commands that answer a new sensor frame (held repeats keep an old source stamp).
    if (m.source.seq !== teleop.lastSourceSeq) {
      teleop.lastSourceSeq = m.source.seq;
      latencyPlot.push("command age", t, m.age_ms);
      latencyPlot.push("sensor→command", t, m.daemon_ms);
    }
    jointsTable();
    $("arm-state").innerHTML =
      `state <b>${m.state}</b> · mode ${m.mode} · ${m.reachable ? "reachable" : "<span class=bad>unreachable</span>"}` +
      ` · IK error ${(m.ik_error_m * 1000).toFixed(1)} mm · target [${m.target.map((v) => v.toFixed(3)).join(", ")}] m`;
    dirty.add(armView);
  },
  gripper(m) {
    setState($("gripper"), m.command);
  },
  robot_state(m) {
    const age = ((Date.now() * 1e6 - m.stamp_ns) / 1e6).toFixed(0);
    $("robot-state").innerHTML = `measured: ${m.driver} · <b class=${m.state === "ok" ? "" : "bad"}>${m.state}</b>` +
      (m.message ? ` · ${m.message}` : "") + ` · ${age} ms old` +
      (m.gripper ? ` · gripper ${(m.gripper.position * 100).toFixed(0)}% open` : "");
    jointsTable();
    dirty.add(armView);
  },
  status(m) {
    const rows = [["daemon", m.daemon_id], ["uptime", `${m.uptime_s.toFixed(1)} s`]];
    for (const [k, v] of Object.entries(m.counters || {})) rows.push([k, typeof v === "object" ? JSON.stringify(v) : v]);
    const e2e = (m.latency_ms || {}).e2e;
    if (e2e) {
      rows.push(["e2e latency", `p50 ${fmt(e2e.p50, 2)} · p99 ${fmt(e2e.p99, 2)} ms`]);
      latencyPlot.push("daemon e2e p50", now(), e2e.p50);
      latencyPlot.push("daemon e2e p99", now(), e2e.p99);
    }
    const target = teleop.target || {};
    for (const b of m.bindings || []) {
      if (target.sensor_id && b.sensor_id !== target.sensor_id && b.robot_id !== target.robot_id) continue;
      rows.push([`binding`, `${b.sensor_id} → ${b.robot_id}`]);
      for (const [k, v] of Object.entries(b)) {
        if (k === "sensor_id" || k === "robot_id") continue;
        if (k === "latency_ms") {
          for (const [stage, s] of Object.entries(v)) rows.push([`  ${stage}`, `p50 ${fmt(s.p50, 2)} · p99 ${fmt(s.p99, 2)} ms`]);
        } else rows.push([`  ${k}`, typeof v === "object" && v !== null ? JSON.stringify(v) : v]);
      }
    }
    const table = $("status");
    table.replaceChildren(...rows.map(([k, v]) => {
      const tr = document.createElement("tr");
      const th = document.createElement("th"), td = document.createElement("td");
      th.textContent = k; td.textContent = v ?? "–";
      tr.append(th, td);
      return tr;
    }));
    teleop.statusAt = now();
  },
  truth(m) {
    $("hand-truth").textContent = m.hand + (m.hand_pose ? ` (${m.hand_pose})` : "") + (m.transition ? " · transition" : "");
    $("gesture-truth").textContent = m.gesture + (typeof m.gesture_phase === "number" ? ` · phase ${m.gesture_phase.toFixed(2)}` : "");
    $("scenario").textContent = `sim scenario ${m.scenario}` + (typeof m.users === "number" ? ` · ${m.users} user(s)` : "");
  },
  liveliness(m) {
    teleop.alive[m.daemon_id] = m.alive;
    const target = teleop.target ? teleop.target.daemon_id : m.daemon_id;
    if (m.daemon_id === target) {
      const pill = $("alive");
      pill.textContent = `daemon ${m.daemon_id}: ${m.alive ? "alive" : "gone"}`;
      pill.className = "pill " + (m.alive ? "ok" : "bad");
    }
  },
  urdf(m) {
    teleop.model = m;
    armView.scale = null;
    const movable = m.joints.filter((j) => j.type !== "fixed").length;
    $("arm-info").textContent = `${m.name} · ${movable} movable joints · from the daemon`;
    dirty.add(armView);
  },
  link(m) {
    const el = $("link");
    el.textContent = m.dropped ? `${m.dropped} of ${m.sent + m.dropped} views dropped for this browser` : "";
  },
  urdf_missing(m) {
    if (!teleop.model) $("arm-info").textContent = `waiting for URDF (${m.error})`;
  },
};

// ---------- connection ----------

let lastRates = now();
// A page opened with ?token=... (a dashboard started with --token-file) carries it to its own WebSocket.
const TOKEN = new URLSearchParams(location.search).get("token");
const withToken = (path) => TOKEN ? `${path}?token=${encodeURIComponent(TOKEN)}` : path;
function connect(delay = 500) {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${withToken("/ws")}`);
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill ok"; delay = 500; };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    teleop.counts[m.kind] = (teleop.counts[m.kind] || 0) + 1;
    teleop.last[m.kind] = m;
    const handle = handlers[m.kind];
    if (handle) handle(m);
  };
  ws.onclose = () => {
    $("conn").textContent = "disconnected"; $("conn").className = "pill bad";
    setTimeout(() => connect(Math.min(delay * 2, 5000)), delay);
  };
}

setInterval(() => {
  const t = now(), dt = t - lastRates;
  lastRates = t;
  const prev = teleop.prevCounts || {};
  const rate = (k) => (((teleop.counts[k] || 0) - (prev[k] || 0)) / dt).toFixed(0);
  $("rates").textContent = `depth ${rate("depth")}/s · skeleton ${rate("skeleton")}/s · joints ${rate("joints")}/s`;
  teleop.prevCounts = { ...teleop.counts };
  if (teleop.statusAt) $("status-age").textContent = `${(t - teleop.statusAt).toFixed(0)} s ago`;
}, 1000);

connect();
requestAnimationFrame(frame);
