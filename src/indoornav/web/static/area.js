"use strict";
// The page of one area: click a start and a goal, plan on the server (indoornav plan's code
// path), draw the path, show the views along it. Coordinates: the overlay's viewBox is the
// preview image's pixels (floor-plan cells times `scale`); world metres are x right, y up.

const AREA = decodeURIComponent(location.pathname.split("/").filter(Boolean).pop());
const $ = (id) => document.getElementById(id);
const api = "/api/area/" + encodeURIComponent(AREA);
const state = { meta: null, start: null, goal: null, result: null, frame: 0, want: null, loading: false,
  busy: false };
// Timings of the last plan, read by the browser test: click -> path drawn, -> first frames.
window.indoornavTimings = {};
window.indoornavState = state;
function emit(name, detail) { document.dispatchEvent(new CustomEvent("indoornav:" + name, { detail })); }

function toSvg(x, y) {
  const m = state.meta;
  return [(x - m.origin[0]) / m.resolution * m.scale, (m.height - (y - m.origin[1]) / m.resolution) * m.scale];
}
function toWorld(px, py) {
  const m = state.meta;
  return [m.origin[0] + px / m.scale * m.resolution, m.origin[1] + (m.height - py / m.scale) * m.resolution];
}
function fmt(v, unit, digits = 2) {
  return v === null || v === undefined ? "\u2014" : Number(v).toFixed(digits) + (unit ? " " + unit : "");
}
function setHint(text) { $("hint").textContent = text; }
function show(el, on) { el.hidden = !on; }

function place(id, x, y) {
  const g = $(id);
  const [px, py] = toSvg(x, y);
  g.setAttribute("transform", `translate(${px.toFixed(2)},${py.toFixed(2)})`);
  g.setAttribute("visibility", "visible");
  g.dataset.x = x; g.dataset.y = y;
}
function hide(id) { $(id).setAttribute("visibility", "hidden"); }
function heading(lineId, yaw, len) {
  // world yaw is counter-clockwise from +x; the image's y axis points down
  const l = $(lineId);
  l.setAttribute("x2", (len * Math.cos(yaw)).toFixed(2));
  l.setAttribute("y2", (-len * Math.sin(yaw)).toFixed(2));
}

function message(text, nearest, rejected) {
  // `rejected`: the point that was refused (world metres), linked to the nearest valid one
  const box = $("message");
  box.textContent = text;
  show(box, !!text);
  const link = $("rejected-link");
  if (nearest && nearest.x !== undefined) {
    place("nearest", nearest.x, nearest.y);
    const label = $("nearest-label");
    label.textContent = `nearest valid point (${nearest.x.toFixed(2)}, ${nearest.y.toFixed(2)}) m`;
    // the label goes on the side of the marker that has room for it
    const right = toSvg(nearest.x, nearest.y)[0] < state.meta.width * state.meta.scale - 240;
    label.setAttribute("x", right ? 11 : -11);
    label.setAttribute("text-anchor", right ? "start" : "end");
    if (rejected) {
      place("rejected", rejected[0], rejected[1]);
      const [ax, ay] = toSvg(rejected[0], rejected[1]), [bx, by] = toSvg(nearest.x, nearest.y);
      link.setAttribute("x1", ax); link.setAttribute("y1", ay); link.setAttribute("x2", bx); link.setAttribute("y2", by);
      link.setAttribute("visibility", "visible");
    } else {
      hide("rejected"); link.setAttribute("visibility", "hidden");
    }
  } else {
    hide("nearest"); hide("rejected"); link.setAttribute("visibility", "hidden");
  }
}

function clearAll() {
  state.start = state.goal = state.result = null;
  for (const id of ["start", "goal", "pose", "nearest"]) hide(id);
  $("path").setAttribute("points", "");
  show($("result"), false); show($("frames"), false); show($("noframes"), false);
  message("");
  emit("path", null);
  setHint("click a start on the floor plan");
}

function drawScalebar() {
  const m = state.meta;
  const target = 150 / (m.scale / m.resolution); // metres in about 150 px
  const nice = [0.5, 1, 2, 5, 10, 20, 50].reduce((a, b) => (Math.abs(b - target) < Math.abs(a - target) ? b : a));
  const px = nice / m.resolution * m.scale;
  const H = m.height * m.scale;
  const g = $("scalebar");
  g.innerHTML = "";
  const ns = "http://www.w3.org/2000/svg";
  const bg = document.createElementNS(ns, "rect");
  bg.setAttribute("x", 8); bg.setAttribute("y", H - 34); bg.setAttribute("width", px + 16); bg.setAttribute("height", 28);
  bg.setAttribute("class", "scale-bg");
  const bar = document.createElementNS(ns, "rect");
  bar.setAttribute("x", 16); bar.setAttribute("y", H - 16); bar.setAttribute("width", px); bar.setAttribute("height", 5);
  bar.setAttribute("class", "scale-bar");
  const t = document.createElementNS(ns, "text");
  t.setAttribute("x", 16); t.setAttribute("y", H - 21); t.setAttribute("class", "scale-text");
  t.textContent = `${nice} m  (1 cell = ${m.resolution} m)`;
  g.append(bg, bar, t);
}

async function post(url, body) {
  const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body) });
  let doc;
  try { doc = await r.json(); } catch (e) { doc = { error: r.status + " " + r.statusText }; }
  return [r.status, doc];
}

async function onClick(ev) {
  if (!state.meta || state.busy) return;
  const svg = $("overlay");
  const pt = svg.createSVGPoint();
  pt.x = ev.clientX; pt.y = ev.clientY;
  const p = pt.matrixTransform(svg.getScreenCTM().inverse());
  const [x, y] = toWorld(p.x, p.y);
  const what = !state.start || state.goal ? "start" : "goal";
  const box = svg.getBoundingClientRect();
  // where the click landed, in pixels from the overlay's corner and in the image's pixels (tests)
  window.indoornavClicks = (window.indoornavClicks || []).concat([{ what, dx: ev.clientX - box.left,
    dy: ev.clientY - box.top, px: p.x, py: p.y, x, y }]);
  const t0 = performance.now();
  const [code, doc] = await post(api + "/check", { what, point: { x, y } });
  if (code !== 200) {
    // the last path stays on screen; the message and the nearest valid point are added
    message(doc.error || "error " + code, doc.nearest, [x, y]);
    $("message").dataset.spec = doc.spec || "";
    setHint(`that ${what} is not valid: click another ${what}`);
    return;
  }
  if (what === "start") clearAll();
  message("");
  state[what] = { x: doc.x, y: doc.y, spec: doc.spec };
  place(what, doc.x, doc.y);
  if (what === "start") {
    heading("yaw", 0, 0);
    setHint("click the goal" + (doc.room ? ` (start in ${doc.room})` : ""));
    return;
  }
  await plan({ x: state.start.x, y: state.start.y }, { x: doc.x, y: doc.y }, t0);
}

async function plan(start, goal, t0) {
  const yawText = $("yaw-deg").value.trim();
  const body = { start, goal, yaw_deg: yawText === "" ? null : Number(yawText) };
  state.busy = true;
  setHint("planning\u2026");
  let code, doc;
  try {
    [code, doc] = await post(api + "/plan", body);
  } finally {
    state.busy = false;
  }
  if (code !== 200) {
    message(doc.error || "error " + code, doc.nearest);
    $("message").dataset.spec = doc.spec ? [].concat(doc.spec).join(" ") : "";
    setHint(code === 429 ? "too many requests: wait a moment" : "pick another point");
    if (doc.what === "goal" || code === 429) { state.goal = null; hide("goal"); }
    return;
  }
  state.result = doc;
  drawResult(doc);
  // wait for the frame with the path on screen, then time it
  await new Promise((res) => requestAnimationFrame(() => requestAnimationFrame(res)));
  window.indoornavTimings = { path_ms: performance.now() - t0, server_s: doc.wall_s };
  $("timing").textContent = `click \u2192 path ${window.indoornavTimings.path_ms.toFixed(0)} ms`;
  if (doc.status === "ok" && doc.keyframes.length && doc.frames) {
    showFrames(doc, t0);
  } else if (doc.status === "ok" && !doc.frames) {
    $("noframes").textContent = "no views: results/scenes/" + AREA + "/mesh.ply is missing (run the scenes stage).";
    show($("noframes"), true);
  }
}

function drawResult(doc) {
  place("start", doc.start[0], doc.start[1]);
  place("goal", doc.goal[0], doc.goal[1]);
  heading("yaw", doc.start_yaw, 18);
  $("path").setAttribute("points", doc.path.map(([x, y]) => toSvg(x, y).map((v) => v.toFixed(2)).join(",")).join(" "));
  $("status").textContent = doc.status;
  $("status").className = "status " + (doc.status === "ok" ? "ok" : "bad");
  $("length").textContent = fmt(doc.length_m, "m") + (doc.rollout_length_m !== null ? ` (expert rollout ${fmt(doc.rollout_length_m, "m")})` : "");
  $("geodesic").textContent = fmt(doc.geodesic_m, "m") + `, straight line ${fmt(doc.euclidean_m, "m")}`;
  $("clearance").textContent = `${fmt(doc.median_clearance_m, "m")} / ${fmt(doc.min_clearance_m, "m")}`;
  $("plantime").textContent = `${fmt(doc.plan_time_s * 1000, "ms", 0)} (OMPL + smoothing; server ${fmt(doc.wall_s * 1000, "ms", 0)})`;
  $("nsteps").textContent = String(doc.n_steps);
  $("rooms").textContent = doc.rooms.length ? doc.rooms.join(" \u2192 ") : "\u2014";
  const rg = doc.room_goal;
  show($("roomgoal-row"), !!rg);
  if (rg) {
    $("roomgoal").textContent = `${rg.text} (${rg.doors === null ? "no route" : rg.doors + " door" + (rg.doors === 1 ? "" : "s")}, ` +
      `${fmt(rg.geodesic_to_room_m, "m")} to the room)`;
  }
  for (const [id, ext] of [["dl-parquet", "parquet"], ["dl-paths", "paths.parquet"], ["dl-dense", "dense.parquet"],
    ["dl-json", "json"], ["dl-png", "png"]]) {
    $(id).href = doc.downloads[ext];
  }
  $("cli").textContent = doc.cli;
  show($("result"), true);
  emit("path", doc);
  if (doc.status !== "ok") {
    message(doc.message, doc.nearest, doc.status === "unreachable" ? doc.goal : null);
    setHint(doc.status + ": click a new start");
  } else {
    message("");
    setHint(`path ok: ${doc.n_steps} steps; drag the slider to see the views, or click a new start`);
  }
}

function frameUrl(step, modality) {
  return `${api}/frame/${state.result.key}/${step}/${modality}.png`;
}

function showFrames(doc, t0) {
  const mods = state.meta.dataset.modalities;
  for (const m of ["rgb", "depth", "semantic"]) $("view-" + m).parentElement.hidden = !mods.includes(m);
  const slider = $("slider");
  slider.max = String(doc.keyframes.length - 1);
  slider.value = "0";
  show($("frames"), true);
  loadFrame(0, t0);
}

function loadFrame(k, t0) {
  // one frame set at a time: a fast drag asks only for where the slider ends up
  state.want = k;
  if (state.loading) return;
  const doc = state.result;
  const step = doc.keyframes[k];
  const st = doc.steps[step];
  const mods = state.meta.dataset.modalities.filter((m) => ["rgb", "depth", "semantic"].includes(m));
  state.loading = true;
  let left = mods.length;
  const done = () => {
    left -= 1;
    if (left > 0) return;
    state.loading = false;
    state.frame = k;
    if (t0 !== undefined) {
      window.indoornavTimings.frames_ms = performance.now() - t0;
      $("timing").textContent += `, \u2192 first frames ${window.indoornavTimings.frames_ms.toFixed(0)} ms`;
    }
    if (state.want !== k && state.result === doc) loadFrame(state.want);
  };
  for (const m of mods) {
    const img = $("view-" + m);
    img.onload = done;
    img.onerror = done;
    img.src = frameUrl(step, m);
  }
  $("frame-caption").textContent =
    `keyframe ${k + 1}/${doc.keyframes.length} \u00b7 step ${st.step} \u00b7 expert action ${st.action_name}` +
    ` \u00b7 ${st.behavior || "\u2014"} \u00b7 ${st.room_name || "no room"}`;
  place("pose", st.x, st.y);
  heading("pose-heading", st.yaw, 14);
  emit("pose", st);
}

async function init() {
  $("title").textContent = AREA;
  document.title = "indoornav: " + AREA;
  const r = await fetch(api);
  const meta = await r.json();
  if (!r.ok) { setHint(meta.error || "unknown area"); return; }
  state.meta = meta;
  emit("meta", meta);
  const W = meta.width * meta.scale, H = meta.height * meta.scale;
  const svg = $("overlay");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const img = $("plan");
  img.width = W; img.height = H;
  img.src = api + "/floorplan.png?scale=" + meta.scale;
  drawScalebar();
  for (const id of ["room-start", "room-goal"]) {
    const sel = $(id);
    const opt = document.createElement("option");
    opt.value = ""; opt.textContent = "(room\u2026)";
    sel.append(opt);
    for (const room of meta.rooms) {
      const o = document.createElement("option");
      o.value = room.name; o.textContent = `${room.name} (${room.area_m2} m\u00b2)`;
      sel.append(o);
    }
  }
  svg.addEventListener("click", onClick);
  $("slider").addEventListener("input", (e) => loadFrame(Number(e.target.value)));
  $("clear").addEventListener("click", clearAll);
  $("plan-rooms").addEventListener("click", async () => {
    const a = $("room-start").value, b = $("room-goal").value;
    if (!a || !b) { message("pick a start room and a goal room"); return; }
    clearAll();
    state.start = { room: a }; state.goal = { room: b };
    await plan({ room: a }, { room: b }, performance.now());
  });
  img.onload = () => { document.body.dataset.ready = "1"; };
  setHint("click a start on the floor plan");
}

init();
