// gpbppo explorer: choose a preference, watch one episode, see it on the front.
// Plain JavaScript over the JSON API of gpbppo.explorer.app; `window.explorer` exposes the
// state (the end-to-end test reads it).
"use strict";

const COLOURS = ["#d68910", "#3478f6", "#2ea043", "#a349a4", "#dc322f"]; // objectives 1..5
const REGION_TINTS = ["#ffebeb", "#ebf0ff", "#ebffeb", "#ffffe1"];
const state = {
  info: null, front: null, scenario: "fixed", preference: null, seed: 0,
  episode: null, t: 0, playing: true, speed: 5, highlight: -1, requests: 0, shown: 0,
};
window.explorer = state;
const $ = (id) => document.getElementById(id);

async function api(path, body) {
  const options = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const response = await fetch(path, options);
  const data = await response.json();
  if (!response.ok) throw new Error(data.detail || response.statusText);
  return data;
}

const fmt = (w) => "[" + w.map((v) => +v.toFixed(2)).join(", ") + "]";

// ------------------------------------------------------------------ preference control
function roundToGrid(w) {
  // entries on the 0.01 grid that sum to exactly 1 (the largest absorbs the rounding)
  const r = w.map((v) => Math.max(0, Math.round(v * 100)));
  const i = r.indexOf(Math.max(...r));
  r[i] += 100 - r.reduce((a, b) => a + b, 0);
  return r.map((v) => v / 100);
}

function setPreference(w, request = true) {
  state.preference = roundToGrid(w);
  $("pref-value").textContent = "w = " + fmt(state.preference);
  if (state.info.num_objectives === 2) $("pref-slider").value = Math.round(state.preference[0] * 100);
  else drawSimplex();
  if (request) requestEpisode();
}

const SIMPLEX = { pad: 22 };
function simplexCorners() {
  const c = $("simplex"), p = SIMPLEX.pad;
  return [[c.width / 2, p], [p, c.height - p], [c.width - p, c.height - p]]; // objectives 1, 2, 3
}

function drawSimplex() {
  const c = $("simplex"), g = c.getContext("2d"), v = simplexCorners();
  g.clearRect(0, 0, c.width, c.height);
  g.beginPath(); g.moveTo(...v[0]); g.lineTo(...v[1]); g.lineTo(...v[2]); g.closePath();
  g.fillStyle = "#f2f4f8"; g.fill(); g.strokeStyle = "#889"; g.stroke();
  g.font = "12px sans-serif";
  v.forEach((p, k) => {
    g.fillStyle = COLOURS[k];
    g.fillText("obj " + (k + 1), p[0] + (k === 0 ? 8 : k === 1 ? -14 : -26), p[1] + (k === 0 ? 4 : 16));
  });
  const w = state.preference;
  const x = w[0] * v[0][0] + w[1] * v[1][0] + w[2] * v[2][0];
  const y = w[0] * v[0][1] + w[1] * v[1][1] + w[2] * v[2][1];
  g.beginPath(); g.arc(x, y, 7, 0, 2 * Math.PI); g.fillStyle = "#23303d"; g.fill();
}

function simplexPoint(event) {
  const c = $("simplex"), rect = c.getBoundingClientRect(), v = simplexCorners();
  const x = (event.clientX - rect.left) * (c.width / rect.width);
  const y = (event.clientY - rect.top) * (c.height / rect.height);
  // barycentric coordinates of (x, y), clamped onto the simplex
  const d = (v[1][1] - v[2][1]) * (v[0][0] - v[2][0]) + (v[2][0] - v[1][0]) * (v[0][1] - v[2][1]);
  let a = ((v[1][1] - v[2][1]) * (x - v[2][0]) + (v[2][0] - v[1][0]) * (y - v[2][1])) / d;
  let b = ((v[2][1] - v[0][1]) * (x - v[2][0]) + (v[0][0] - v[2][0]) * (y - v[2][1])) / d;
  let w = [a, b, 1 - a - b].map((u) => Math.max(0, u));
  const s = w.reduce((p, q) => p + q, 0);
  return w.map((u) => u / s);
}

function setupPreferenceControl() {
  const k = state.info.num_objectives;
  if (k === 2) {
    $("preference-k2").hidden = false;
    $("pref-slider").addEventListener("input", (e) => {
      const w1 = e.target.value / 100;
      setPreference([w1, 1 - w1]);
    });
  } else {
    $("preference-k3").hidden = false;
    const c = $("simplex");
    let dragging = false;
    c.addEventListener("pointerdown", (e) => { dragging = true; c.setPointerCapture(e.pointerId); setPreference(simplexPoint(e), false); });
    c.addEventListener("pointermove", (e) => { if (dragging) setPreference(simplexPoint(e), false); });
    c.addEventListener("pointerup", (e) => { dragging = false; setPreference(simplexPoint(e)); });
  }
  setPreference(Array(k).fill(0).map((_, i) => (i === 0 ? 1 - (k - 1) * Math.floor(100 / k) / 100 : Math.floor(100 / k) / 100)), false);
}

// ---------------------------------------------------------------------- scenarios
function parseSequence(text) {
  return text.split(";").map((s) => s.trim()).filter(Boolean)
    .map((s) => s.split(",").map(Number));
}

function scenarioBody() {
  const seed = state.seed;
  if (state.scenario === "fixed") return { preference: state.preference, seed };
  if (state.scenario === "time-shift") {
    return { sequence: parseSequence($("ts-sequence").value), period: Number($("ts-period").value), seed };
  }
  return { lookahead: Number($("rs-lookahead").value), rollouts: Number($("rs-rollouts").value), start: state.preference, seed };
}

function setupScenarios() {
  const k = state.info.num_objectives;
  const corners = [...Array(k).keys()].map((i) => [...Array(k).keys()].map((j) => (i === j ? 1 : 0)));
  $("ts-sequence").value = corners.slice(0, 2).map((w) => w.join(",")).join("; ");
  $("ts-period").max = state.info.horizon;
  for (const L of state.info.lookaheads) {
    const o = document.createElement("option"); o.value = L; o.textContent = L; $("rs-lookahead").append(o);
  }
  document.querySelectorAll("#scenario-tabs button").forEach((b) => b.addEventListener("click", () => {
    state.scenario = b.dataset.scenario;
    document.querySelectorAll("#scenario-tabs button").forEach((x) => x.classList.toggle("active", x === b));
    for (const name of ["fixed", "time-shift", "region-shift"]) $("opts-" + name).hidden = name !== state.scenario;
    requestEpisode();
  }));
  $("ts-add").addEventListener("click", () => {
    const v = $("ts-sequence").value.trim();
    $("ts-sequence").value = (v ? v + "; " : "") + state.preference.join(",");
    requestEpisode();
  });
  for (const id of ["ts-sequence", "ts-period", "rs-lookahead", "rs-rollouts"]) $(id).addEventListener("change", requestEpisode);
}

// ------------------------------------------------------------------------ episodes
async function requestEpisode() {
  const id = ++state.requests;
  $("status").textContent = "computing…";
  try {
    const episode = await api("/api/episode/" + state.scenario, scenarioBody());
    if (id !== state.requests) return; // a newer request is on its way
    $("error").textContent = "";
    state.episode = episode;
    state.t = 0;
    $("scrub").max = episode.steps.length;
    state.highlight = nearestFrontPoint(state.scenario === "fixed" ? state.preference : null);
    $("status").textContent = `return ${episode.return.toFixed(2)}, objectives ${fmt(episode.objective_totals)}`;
    state.shown = id;
    document.body.dataset.episode = String(id);
    drawAll();
  } catch (err) {
    if (id === state.requests) { $("error").textContent = err.message; $("status").textContent = ""; }
  }
}

function frameAt(t) {
  // items and agent after t steps, replayed from the initial state
  const ep = state.episode;
  const items = ep.initial.items.map((row) => row.slice());
  let agent = ep.initial.agent;
  for (let s = 0; s < t; s++) {
    const step = ep.steps[s];
    agent = step.agent;
    if (step.reward.some((r) => r > 0)) items[agent[0]][agent[1]] = 0;
  }
  return { items, agent };
}

// ------------------------------------------------------------------------- drawing
function drawGrid() {
  const c = $("grid"), g = c.getContext("2d"), info = state.info;
  const cell = Math.floor(Math.min(c.width / info.width, c.height / info.height));
  const { items, agent } = frameAt(state.t);
  const regions = state.scenario === "region-shift";
  g.clearRect(0, 0, c.width, c.height);
  for (let r = 0; r < info.height; r++) {
    for (let q = 0; q < info.width; q++) {
      g.fillStyle = info.walls[r][q] ? "#3c3c3c" : regions ? REGION_TINTS[info.region_map[r][q] % 4] : "#f5f5f0";
      g.fillRect(q * cell, r * cell, cell, cell);
      g.strokeStyle = "#ccc"; g.strokeRect(q * cell, r * cell, cell, cell);
      const item = items[r][q];
      if (item > 0) {
        g.fillStyle = COLOURS[(item - 1) % COLOURS.length];
        g.fillRect(q * cell + cell * 0.22, r * cell + cell * 0.22, cell * 0.56, cell * 0.56);
      }
    }
  }
  g.beginPath();
  g.arc(agent[1] * cell + cell / 2, agent[0] * cell + cell / 2, cell * 0.32, 0, 2 * Math.PI);
  g.fillStyle = "#141414"; g.fill();
  if (regions) {
    g.font = "11px sans-serif"; g.fillStyle = "#556";
    info.region_preferences.forEach((w, i) => {
      const col = info.region_map[0].indexOf(i);
      if (col >= 0) g.fillText("region " + i + " " + fmt(w), col * cell + 3, info.height * cell - 4);
    });
  }
  const ep = state.episode, t = state.t;
  const cum = t > 0 ? ep.steps[t - 1].cumulative : Array(info.num_objectives).fill(0);
  $("collected").innerHTML = cum.map((v, k) =>
    `<span><span class="swatch" style="background:${COLOURS[k]}"></span>objective ${k + 1}: ${v}</span>`).join("");
  $("step-label").textContent = `step ${t} / ${ep.steps.length}` + (t > 0 ? ` (${ep.steps[t - 1].action_name})` : "");
  $("scrub").value = t;
}

function drawTimeline() {
  const c = $("timeline"), g = c.getContext("2d"), steps = state.episode.steps;
  const w = c.width / steps.length;
  g.clearRect(0, 0, c.width, c.height);
  steps.forEach((s, t) => {
    let y = 0;
    s.preference.forEach((p, k) => {
      g.fillStyle = COLOURS[k];
      g.fillRect(t * w, y, Math.ceil(w), p * (c.height - 8));
      y += p * (c.height - 8);
    });
  });
  g.fillStyle = "#000";
  g.fillRect(Math.min(state.t, steps.length - 1) * w, c.height - 6, Math.max(w, 2), 6);
}

function axes(g, c, x0, y0, xr, yr, xl, yl) {
  // xr, yr: [min, max] of each axis
  g.strokeStyle = "#888"; g.beginPath(); g.moveTo(x0, 8); g.lineTo(x0, y0); g.lineTo(c.width - 8, y0); g.stroke();
  g.fillStyle = "#445"; g.font = "11px sans-serif";
  g.fillText(xl, (c.width - g.measureText(xl).width) / 2, y0 + 16);
  g.save(); g.translate(10, (y0 - g.measureText(yl).width) / 2); g.rotate(Math.PI / 2); g.fillText(yl, 0, 0); g.restore();
  const label = (v) => (Number.isInteger(v) ? String(v) : v.toFixed(1));
  g.fillText(label(xr[0]), x0, y0 + 16); g.fillText(label(xr[1]), c.width - 28, y0 + 16);
  g.fillText(label(yr[0]), 14, y0); g.fillText(label(yr[1]), 14, 16);
}

function range(values) {
  const lo = Math.min(...values), hi = Math.max(...values), pad = Math.max(0.25, (hi - lo) * 0.08);
  return [Math.max(0, Math.floor((lo - pad) * 2) / 2), Math.ceil((hi + pad) * 2) / 2];
}

function nearestFrontPoint(w) {
  if (!w || !state.front) return -1;
  let best = -1, dist = Infinity;
  state.front.preferences.forEach((p, i) => {
    const d = p.reduce((a, v, k) => a + Math.abs(v - w[k]), 0);
    if (d < dist) { dist = d; best = i; }
  });
  return best;
}

function drawFront() {
  const c = $("front"), g = c.getContext("2d"), f = state.front;
  const pts = f.objectives, k = state.info.num_objectives;
  const x0 = 40, y0 = c.height - 24;
  const outcome = state.episode ? [state.episode.objective_totals] : [];
  const xr = range([...pts, ...outcome].map((p) => p[0]));
  const yr = range([...pts, ...outcome].map((p) => p[1]));
  const X = (v) => x0 + ((v - xr[0]) / (xr[1] - xr[0])) * (c.width - x0 - 12);
  const Y = (v) => y0 - ((v - yr[0]) / (yr[1] - yr[0])) * (y0 - 12);
  g.clearRect(0, 0, c.width, c.height);
  axes(g, c, x0, y0, xr, yr, "objective 1 reward", "objective 2 reward");
  const z = k > 2 ? pts.map((p) => p[2]) : [0, 1];
  const zmin = Math.min(...z), zspan = Math.max(Math.max(...z) - zmin, 1e-9);
  pts.forEach((p, i) => {
    const shade = k > 2 ? (p[2] - zmin) / zspan : f.preferences[i][0];
    g.fillStyle = `hsl(${220 - 180 * shade}, 60%, 55%)`;
    g.beginPath(); g.arc(X(p[0]), Y(p[1]), k > 2 ? 2.2 : 3, 0, 2 * Math.PI); g.fill();
  });
  if (state.highlight >= 0) {
    const p = pts[state.highlight];
    g.strokeStyle = "#d00"; g.lineWidth = 2.5;
    g.beginPath(); g.arc(X(p[0]), Y(p[1]), 8, 0, 2 * Math.PI); g.stroke(); g.lineWidth = 1;
  }
  if (state.episode) {
    const o = state.episode.objective_totals, x = X(o[0]), y = Y(o[1]);
    g.strokeStyle = "#000"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(x - 6, y - 6); g.lineTo(x + 6, y + 6); g.moveTo(x + 6, y - 6); g.lineTo(x - 6, y + 6); g.stroke();
    g.lineWidth = 1;
  }
  const colour = k > 2 ? `colour: objective 3 (${zmin.toFixed(1)} blue to ${(zmin + zspan).toFixed(1)} yellow)` : "colour: w1 (0 blue to 1 yellow)";
  $("front-note").textContent = `${pts.length} preferences (${f.source}); ${colour}. ` +
    "Red ring: the front point of the current preference; X: this episode's outcome." +
    (k > 2 ? " Projection on objectives 1 and 2." : "");
}

function drawChart() {
  const c = $("chart"), g = c.getContext("2d"), steps = state.episode.steps, k = state.info.num_objectives;
  const x0 = 40, y0 = c.height - 22, T = steps.length;
  const ymax = Math.max(1, ...steps[T - 1].cumulative);
  const X = (t) => x0 + (t / T) * (c.width - x0 - 12), Y = (v) => y0 - (v / ymax) * (y0 - 12);
  g.clearRect(0, 0, c.width, c.height);
  axes(g, c, x0, y0, [0, T], [0, ymax], "step", "collected");
  for (let j = 0; j < k; j++) {
    g.strokeStyle = COLOURS[j]; g.lineWidth = 2; g.beginPath(); g.moveTo(X(0), Y(0));
    for (let t = 1; t <= state.t; t++) g.lineTo(X(t), Y(steps[t - 1].cumulative[j]));
    g.stroke();
  }
  g.lineWidth = 1;
}

function drawAll() {
  if (!state.episode) return;
  drawGrid(); drawTimeline(); drawFront(); drawChart();
}

// -------------------------------------------------------------------------- playback
function setupPlayback() {
  $("play").addEventListener("click", () => {
    state.playing = !state.playing;
    $("play").textContent = state.playing ? "pause" : "play";
    if (state.playing && state.episode && state.t >= state.episode.steps.length) state.t = 0;
  });
  $("speed").addEventListener("change", (e) => { state.speed = Number(e.target.value); schedule(); });
  $("scrub").addEventListener("input", (e) => { state.t = Number(e.target.value); drawAll(); });
  $("seed").addEventListener("change", (e) => { state.seed = Math.max(0, Math.floor(Number(e.target.value) || 0)); requestEpisode(); });
  $("new-seed").addEventListener("click", () => {
    state.seed = Math.floor(Math.random() * 1e6); $("seed").value = state.seed; requestEpisode();
  });
  schedule();
}

let timer = null;
function schedule() {
  clearInterval(timer);
  timer = setInterval(() => {
    if (!state.playing || !state.episode) return;
    if (state.t < state.episode.steps.length) { state.t += 1; drawAll(); }
  }, 1000 / state.speed);
}

async function main() {
  try {
    state.info = await api("/api/info");
    state.front = await api("/api/front");
  } catch (err) { $("error").textContent = err.message; return; }
  const info = state.info;
  $("run-info").textContent = `${info.run} · ${info.env_id} · ${info.description}`;
  const cell = 40;
  $("grid").width = info.width * cell; $("grid").height = info.height * cell;
  $("timeline").width = info.width * cell;
  setupPreferenceControl();
  setupScenarios();
  setupPlayback();
  requestEpisode();
}

main();
