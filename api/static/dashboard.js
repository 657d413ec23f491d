// DeepSpatial dashboard: the papers' top-down display in a browser, fed by /api/v1/stream (SSE).
// No external code: plain DOM + canvas, so it works offline on the robot's own network.
"use strict";

const API = "/api/v1";
const HORIZON_COLOURS = { 1: "#1570ef", 3: "#12b76a", 5: "#d92d20" };
const FALLBACK_COLOURS = ["#1570ef", "#12b76a", "#d92d20", "#7a5af8", "#ee46bc"];
const VIEW_RANGE_M = 6.0;          // metres from the robot to the canvas edge
const DEFAULT_ROBOT_RADIUS_M = 0.3;
const RECENT_EVENTS = 15;

const state = { lastEventId: null, events: [], horizons: [] };

function num(v, digits = 2) {
  return (typeof v === "number" && isFinite(v)) ? v.toFixed(digits) : "–";
}

function xy(p) {
  if (Array.isArray(p)) return [Number(p[0]), Number(p[1])];
  if (p && typeof p === "object") return [Number(p.x), Number(p.y)];
  return [NaN, NaN];
}

function robotPose(status) {
  const r = status.robot || status.pose || (status.egomotion && status.egomotion.pose) || {};
  return {
    x: Number(r.x) || 0, y: Number(r.y) || 0, yaw: Number(r.yaw) || 0,
    radius: Number(status.robot_radius_m || r.radius_m) || DEFAULT_ROBOT_RADIUS_M,
  };
}

function predictionsOf(track) {
  const threshold = track.forecast && Number(track.forecast.threshold_m);
  const preds = (track.forecast && track.forecast.predictions) || track.predictions || [];
  return preds.map((p) => ({ threshold_m: threshold, ...p }));
}

function horizonColour(h) {
  if (HORIZON_COLOURS[h]) return HORIZON_COLOURS[h];
  const i = state.horizons.indexOf(h);
  return FALLBACK_COLOURS[(i >= 0 ? i : 0) % FALLBACK_COLOURS.length];
}

// ---- the scene -------------------------------------------------------------------------------------
function drawScene(status, tracks) {
  const canvas = document.getElementById("scene");
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, cx = W / 2, cy = H / 2;
  const ppm = Math.min(W, H) / (2 * VIEW_RANGE_M);
  const robot = robotPose(status);
  const c = Math.cos(robot.yaw), s = Math.sin(robot.yaw);
  // odom (x, y) -> robot frame (forward, left) -> screen (up = forward, left = left)
  const toScreen = (p) => {
    const [x, y] = xy(p);
    const dx = x - robot.x, dy = y - robot.y;
    const f = c * dx + s * dy, l = -s * dx + c * dy;
    return [cx - l * ppm, cy - f * ppm];
  };
  const rot = (heading) => heading - robot.yaw; // heading in the robot frame

  ctx.clearRect(0, 0, W, H);
  ctx.strokeStyle = "#eaecf0"; ctx.lineWidth = 1; ctx.fillStyle = "#98a2b3"; ctx.font = "11px sans-serif";
  for (let r = 1; r <= VIEW_RANGE_M; r++) {
    ctx.beginPath(); ctx.arc(cx, cy, r * ppm, 0, 2 * Math.PI); ctx.stroke();
    ctx.fillText(`${r} m`, cx + 3, cy - r * ppm + 12);
  }
  ctx.beginPath(); ctx.moveTo(cx, 0); ctx.lineTo(cx, H); ctx.moveTo(0, cy); ctx.lineTo(W, cy); ctx.stroke();

  // robot: footprint circle and heading
  ctx.strokeStyle = "#1d2330"; ctx.lineWidth = 2; ctx.fillStyle = "rgba(29,35,48,0.08)";
  ctx.beginPath(); ctx.arc(cx, cy, robot.radius * ppm, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx, cy - robot.radius * ppm * 1.8); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(cx - 6, cy - robot.radius * ppm * 1.8 + 9);
  ctx.lineTo(cx, cy - robot.radius * ppm * 1.8); ctx.lineTo(cx + 6, cy - robot.radius * ppm * 1.8 + 9); ctx.stroke();

  let predCount = 0, collisionCount = 0;
  const list = document.getElementById("track-list");
  list.replaceChildren();
  for (const t of tracks) {
    const [px, py] = toScreen(t.position);
    if (!isFinite(px) || !isFinite(py)) continue;
    const preds = predictionsOf(t);
    // predicted positions, joined to the track by a faint line
    ctx.setLineDash([4, 4]); ctx.strokeStyle = "#98a2b3"; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(px, py);
    for (const p of preds) { const [qx, qy] = toScreen(p.position); if (isFinite(qx)) ctx.lineTo(qx, qy); }
    ctx.stroke(); ctx.setLineDash([]);
    for (const p of preds) {
      const [qx, qy] = toScreen(p.position);
      if (!isFinite(qx) || !isFinite(qy)) continue;
      predCount++;
      ctx.fillStyle = horizonColour(Number(p.horizon_s));
      ctx.beginPath(); ctx.arc(qx, qy, 6, 0, 2 * Math.PI); ctx.fill();
      if (p.collision) {
        collisionCount++;
        ctx.strokeStyle = "#f79009"; ctx.lineWidth = 4;
        ctx.beginPath(); ctx.arc(qx, qy, Math.max(14, (Number(p.threshold_m) || 0.5) * ppm), 0, 2 * Math.PI); ctx.stroke();
      }
    }
    const dynamic = t.dynamic !== false;
    if (dynamic) {
      const v = xy(t.velocity);
      const speed = Number(t.speed_mps ?? Math.hypot(v[0], v[1])) || 0;
      const heading = Number(t.heading_rad ?? Math.atan2(v[1], v[0])) || 0;
      const a = rot(heading), len = Math.max(16, Math.min(90, speed * ppm));
      // screen direction of a robot-frame heading a: forward = up, left = left
      const ux = -Math.sin(a), uy = -Math.cos(a);
      const ex = px + ux * len, ey = py + uy * len;
      ctx.strokeStyle = "#6941c6"; ctx.fillStyle = "#6941c6"; ctx.lineWidth = 3;
      ctx.beginPath(); ctx.moveTo(px, py); ctx.lineTo(ex, ey); ctx.stroke();
      ctx.beginPath(); ctx.moveTo(ex, ey);
      ctx.lineTo(ex - ux * 10 - uy * 6, ey - uy * 10 + ux * 6); ctx.lineTo(ex - ux * 10 + uy * 6, ey - uy * 10 - ux * 6);
      ctx.closePath(); ctx.fill();
      ctx.beginPath(); ctx.arc(px, py, 5, 0, 2 * Math.PI); ctx.fill();
    } else {
      ctx.fillStyle = "#98a2b3"; ctx.beginPath(); ctx.arc(px, py, 9, 0, 2 * Math.PI); ctx.fill();
    }
    ctx.fillStyle = "#1d2330"; ctx.font = "12px sans-serif";
    ctx.fillText(`#${t.id} ${t.class_name || ""}`, px + 10, py - 8);
    const li = document.createElement("li");
    li.dataset.trackId = t.id; li.dataset.className = t.class_name || ""; li.dataset.shape = dynamic ? "arrow" : "circle";
    li.dataset.predictionCount = preds.length;
    list.appendChild(li);
  }
  canvas.dataset.trackCount = String(tracks.length);
  canvas.dataset.predictionCount = String(predCount);
  canvas.dataset.collisionCount = String(collisionCount);
  canvas.dataset.robotDrawn = "true";
}

// ---- banner and status -----------------------------------------------------------------------------
function showStatus(status) {
  const banner = document.getElementById("state-banner");
  const st = String(status.state || "unknown");
  banner.textContent = st;
  banner.dataset.state = st;
  banner.className = `banner state-${st}`;
  const d = status.decision || {};
  document.getElementById("decision-reason").textContent =
    d.action ? `${d.action}: ${d.reason || ""}` : (status.reason || "");
  const dl = document.getElementById("status-list");
  const rows = [];
  const since = Number(status.state_since_s);
  if ("time_in_state_s" in status) rows.push(["time in state", `${num(status.time_in_state_s, 1)} s`]);
  else if (since > 1e9) rows.push(["time in state", `${num(Date.now() / 1000 - since, 1)} s`]);
  if (status.policy) rows.push(["policy", String(status.policy) + (status.latched ? " · fault LATCHED" : "")]);
  if (status.failure) rows.push(["failure", String(status.failure)]);
  for (const [name, info] of Object.entries(status.inputs || {})) {
    if (info && typeof info === "object") rows.push([name, `age ${num(info.age_s)} s · ${num(info.rate_hz, 1)} Hz`]);
  }
  const ego = status.egomotion || {};
  if ("lvs_mps" in ego || "avs_radps" in ego) rows.push(["LVS / AVS", `${num(ego.lvs_mps)} m/s · ${num(ego.avs_radps)} rad/s`]);
  if (status.dropped_frames !== undefined) rows.push(["dropped frames", String(status.dropped_frames)]);
  const timings = status.frame_timings_ms || {};
  if (Object.keys(timings).length) rows.push(["frame ms", Object.entries(timings).map(([k, v]) => `${k.replace(/_ms$/, "")} ${num(v)}`).join(" · ")]);
  const log = status.events || status.event_log || {};
  if ("queue_depth" in log) rows.push(["event log", `${log.writable ? "writable" : "NOT writable"} · queue ${log.queue_depth}/${log.queue_size} · dropped ${log.dropped}`]);
  dl.replaceChildren(...rows.flatMap(([k, v]) => {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = v;
    return [dt, dd];
  }));
}

// ---- events, Table II and the per-horizon plot ------------------------------------------------------
function cell(text) { const td = document.createElement("td"); td.textContent = text; return td; }
function stats(s) { return s ? `${num(s.mean)} / ${num(s.min)} / ${num(s.max)}` : "–"; }

function showSummary(rows) {
  const body = document.querySelector("#summary-table tbody");
  body.replaceChildren(...rows.map((r) => {
    const tr = document.createElement("tr");
    tr.dataset.horizon = r.horizon_s;
    tr.append(cell(num(r.horizon_s, 1)), cell(String(r.count)), cell(stats(r.predicted_distance_m)),
      cell(stats(r.actual_distance_m)), cell(stats(r.robot_speed_mps)), cell(stats(r.object_speed_mps)));
    return tr;
  }));
  state.horizons = rows.map((r) => Number(r.horizon_s));
  drawBars(rows);
}

function drawBars(rows) {
  const canvas = document.getElementById("horizon-plot");
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, pad = 28;
  ctx.clearRect(0, 0, W, H);
  const max = Math.max(1, ...rows.map((r) => r.count));
  const bw = rows.length ? (W - 2 * pad) / rows.length : 0;
  ctx.font = "11px sans-serif";
  rows.forEach((r, i) => {
    const h = (H - 2 * pad) * r.count / max;
    const x = pad + i * bw + bw * 0.15, y = H - pad - h;
    ctx.fillStyle = horizonColour(Number(r.horizon_s));
    ctx.fillRect(x, y, bw * 0.7, h);
    ctx.fillStyle = "#1d2330";
    ctx.fillText(String(r.count), x + bw * 0.3, y - 4);
    ctx.fillText(`${num(r.horizon_s, 1)} s`, x + bw * 0.25, H - pad + 14);
  });
  ctx.strokeStyle = "#98a2b3"; ctx.beginPath(); ctx.moveTo(pad, H - pad); ctx.lineTo(W - pad, H - pad); ctx.stroke();
  canvas.dataset.bars = rows.map((r) => `${r.horizon_s}:${r.count}`).join(",");
}

function eventStamp(e) {
  const t = e.start_s ?? e.stamp_s ?? e.t_s;
  return (typeof t === "number") ? new Date(t * 1000).toLocaleTimeString() : "–";
}

function showEvents() {
  const body = document.querySelector("#events-table tbody");
  const recent = state.events.slice(-RECENT_EVENTS).reverse();
  body.replaceChildren(...recent.map((e) => {
    const tr = document.createElement("tr");
    tr.dataset.eventId = e.id; tr.dataset.kind = e.kind; tr.className = `kind-${e.kind}`;
    const detail = e.reason || e.decision || e.to_state || e.state || "";
    const idCell = cell("");
    if (e.kind === "collision") { // an episode opens on its own page: picture, fields, recorded frames
      const a = document.createElement("a");
      a.href = `/static/event.html?id=${e.id}`; a.textContent = String(e.id); idCell.append(a);
    } else {
      idCell.textContent = String(e.id);
    }
    tr.append(idCell, cell(eventStamp(e)), cell(String(e.kind)),
      cell(e.horizon_s == null ? "" : num(e.horizon_s, 1)), cell(e.track_id == null ? "" : String(e.track_id)),
      cell(e.class_name || ""), cell(typeof detail === "string" ? detail : JSON.stringify(detail)));
    return tr;
  }));
  document.getElementById("events-table").dataset.eventCount = String(state.events.length);
}

async function getJson(path) {
  const r = await fetch(API + path, { headers: { Accept: "application/json" } });
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

async function refreshEvents() {
  try {
    for (let page = 0; page < 50; page++) { // follow the cursor to the newest events
      const q = state.lastEventId == null ? "" : `&cursor=${state.lastEventId}`;
      const res = await getJson(`/events?limit=500${q}`);
      if (res.items.length) {
        state.events = state.events.concat(res.items).slice(-RECENT_EVENTS);
        state.lastEventId = res.items[res.items.length - 1].id;
      }
      if (res.next_cursor == null) break;
    }
    showEvents();
    showSummary((await getJson("/events/summary")).rows);
  } catch (err) {
    console.warn("events refresh failed", err);
  }
}

// ---- the live stream -------------------------------------------------------------------------------
function connect() {
  const indicator = document.getElementById("stream-status");
  const es = new EventSource(`${API}/stream`);
  es.addEventListener("open", () => { indicator.textContent = "stream: live"; indicator.dataset.connected = "true"; });
  es.addEventListener("error", () => { indicator.textContent = "stream: reconnecting"; indicator.dataset.connected = "false"; });
  es.addEventListener("snapshot", (msg) => {
    const snap = JSON.parse(msg.data);
    showStatus(snap.status || {});
    drawScene(snap.status || {}, snap.tracks || []);
  });
  return es;
}

window.addEventListener("DOMContentLoaded", () => {
  connect();
  refreshEvents();
  setInterval(refreshEvents, 2000);
});
