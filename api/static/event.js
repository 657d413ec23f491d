// The event page: one collision episode's fields, its picture and the camera frames recorded around it.
"use strict";

const API = "/api/v1";
const FIELDS = [["start_s", "opened (ISO 8601)"], ["end_s", "closed (ISO 8601)"], ["horizon_s", "horizon s"],
  ["track_id", "track"], ["class_name", "class"], ["predicted_distance_m", "predicted distance m"],
  ["actual_distance_m", "actual distance m"], ["robot_speed_mps", "robot speed m/s"],
  ["object_speed_mps", "object speed m/s"], ["decision", "decision"], ["state", "state"], ["reason", "reason"],
  ["recording", "recording (MCAP)"]];

function iso(t) {
  return typeof t === "number" ? new Date(t * 1000).toISOString() : "–";
}

function show(id, e) {
  document.getElementById("event-title").textContent = `event ${id}: ${e.class_name || e.kind}`;
  const dl = document.getElementById("event-fields");
  dl.replaceChildren(...FIELDS.flatMap(([key, label]) => {
    const dt = document.createElement("dt"); dt.textContent = label;
    const dd = document.createElement("dd");
    const v = e[key];
    dd.textContent = key.endsWith("_s") && key !== "horizon_s" ? iso(v)
      : (typeof v === "number" ? v.toFixed(3).replace(/\.?0+$/, "") : (v == null ? "–" : String(v)));
    return [dt, dd];
  }));
}

async function main() {
  const id = Number(new URLSearchParams(location.search).get("id"));
  const status = document.getElementById("event-status");
  try {
    // the three requests at once: the picture and the frame list do not wait for the fields
    const img = document.getElementById("event-plot");
    img.onload = () => { img.dataset.loaded = "true"; };
    img.src = `${API}/events/${id}/plot.png`;
    const [r, listed] = await Promise.all([fetch(`${API}/events/${id}`), fetch(`${API}/events/${id}/frames`)]);
    if (!r.ok) throw new Error(`event ${id}: HTTP ${r.status}`);
    show(id, await r.json());
    const frames = listed.ok ? await listed.json() : { items: [], available: false };
    const box = document.getElementById("event-frames");
    box.replaceChildren(...(frames.items || []).map((f) => {
      const fig = document.createElement("figure");
      const im = document.createElement("img");
      im.src = `${API}/events/${id}/frames/${f.index}`; im.width = 160; im.alt = `${f.camera || "camera"} frame at ${f.offset_s.toFixed(1)} s`;
      const cap = document.createElement("figcaption"); cap.textContent = `${f.camera ? f.camera + " " : ""}${f.offset_s >= 0 ? "+" : ""}${f.offset_s.toFixed(1)} s`;
      fig.append(im, cap);
      return fig;
    }));
    box.dataset.frameCount = String((frames.items || []).length);
    status.textContent = frames.available ? `${frames.items.length} recorded frame(s)` : "no recording on disk";
    status.dataset.loaded = "true";
  } catch (err) {
    status.textContent = String(err);
    status.dataset.loaded = "error";
  }
}

main();
