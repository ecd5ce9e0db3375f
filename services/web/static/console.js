// The console: the session's state from the web service after every change, and the controls.
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const view = { socket: null, state: null, shown: [] };
window.manamiConsole = view; // for tests and the benchmark: when each step was shown

function fmt(value, unit) { return value === null || value === undefined ? "–" : `${Math.round(value * 10) / 10}${unit}`; }

function mark(id, text, degraded) {
  const cell = $(id); cell.textContent = text; cell.className = degraded ? "degraded" : "";
  if (degraded) cell.textContent += " (degraded)";
}

function heat(table, rows, columns, rowNames) {
  let max = 1e-9;
  for (const row of rows) for (const v of row) if (v !== null) max = Math.max(max, Math.abs(v));
  // the column names come over the bus (the learner's tables): text, never markup
  let html = "<tr><th></th>" + columns.map((c) => `<th>${String(c).replace(/&/g, "&amp;").replace(/</g, "&lt;")}</th>`).join("") + "</tr>";
  rows.forEach((row, i) => {
    html += `<tr><th>${rowNames[i]}</th>` + row.map((v) => {
      if (v === null) return "<td>∞</td>"; // a bandit's index of a category never tried
      const a = Math.abs(v) / max, color = v >= 0 ? `rgba(40,160,60,${a})` : `rgba(200,40,40,${a})`;
      return `<td style="background:${color}">${v.toFixed(2)}</td>`;
    }).join("") + "</tr>";
  });
  table.innerHTML = html;
}

function plot(history) {
  const canvas = $("plot"), g = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#ccc"; g.beginPath(); g.moveTo(0, h / 2); g.lineTo(w, h / 2); g.stroke();
  if (history.length === 0) return;
  const x = (i) => (history.length === 1 ? w / 2 : (i / (history.length - 1)) * (w - 10) + 5);
  const lines = [["talk", "#2a6fdb", 60], ["reward", "#e07a10", 10]];
  for (const [key, color, scale] of lines) {
    g.strokeStyle = color; g.lineWidth = 2; g.beginPath();
    history.forEach((p, i) => {
      const v = p[key] === null ? 0 : p[key];
      const y = h / 2 - (v / scale) * (h / 2 - 6);
      if (i === 0) g.moveTo(x(i), y); else g.lineTo(x(i), y);
    });
    g.stroke();
    g.fillStyle = color; g.fillText(`${key} (±${scale})`, key === "talk" ? 8 : 90, 12);
  }
}

function show(state) {
  view.state = state;
  const step = state.step;
  $("mode").textContent = state.stopped ? "stopped" : state.paused ? "paused" : "running";
  if (state.presenting) $("presenting").textContent = `${state.presenting.category} / ${state.presenting.action} (step ${state.presenting.step})`;
  if (step) {
    $("step").textContent = step.step; $("state").textContent = step.state; $("next").textContent = step.next_state;
    $("category").textContent = step.category; $("action").textContent = step.action;
    mark("talk", fmt(step.talk, " s"), step.degraded.includes("audio"));
    const off = (sensor, shown) => (step.not_sensed.includes(sensor) ? "not sensed (no consent)" : shown);
    mark("distance", off("distance", fmt(step.distance, " cm")), step.degraded.includes("range"));
    mark("emotion", off("emotion", step.emotion === null ? "–" : step.emotion), step.degraded.includes("vision"));
    $("score").textContent = step.score; $("reward").textContent = step.reward;
    $("forgot").textContent = step.forgot ? "forgot: Q-table reset" : "";
    document.body.dataset.step = step.step;
    if (!view.shown.length || view.shown[view.shown.length - 1].step !== step.step) {
      view.shown.push({ step: step.step, settled: step.time * 1000, shown: Date.now(), talk: step.talk,
                        distance: step.distance, emotion: step.emotion });
    }
  }
  // the learner's own tables, as it puts them on the bus (learner/tables); the baselines have no Q or R
  heat($("q"), state.q, state.columns, ["S0 negative", "S1 neutral", "S2 positive", "S3 very positive"]);
  heat($("r"), state.r.length ? [state.r] : [], state.categories, ["R"]);
  const learned = state.learned;
  $("values-title").textContent = learned ? `What ${learned.algorithm} ranks in S${learned.state} after step ${learned.step}` : "What it ranks now";
  heat($("values"), state.values.length ? [state.values] : [], state.columns, ["value"]);
  plot(state.history);
  $("services").innerHTML = Object.entries(state.alive).map(([name, up]) =>
    `<span class="${up ? "alive" : "dead"}">${up ? "●" : "○"} ${name}</span>`).join(" &nbsp; ");
  $("markers").innerHTML = state.markers.map((m) => `<div>step ${m.step}: ${m.note.replace(/</g, "&lt;")}` +
    (m.warning ? ` <span class="warning" title="${m.warning.replace(/&/g, "&amp;").replace(/"/g, "&quot;").replace(/</g, "&lt;")}">⚠ may be personal data</span>` : "") +
    "</div>").join("");
}

function tick() {
  if (!view.state) return;
  const seconds = Math.max(0, Math.floor(Date.now() / 1000 - view.state.started));
  $("timer").textContent = `${Math.floor(seconds / 60)}:${String(seconds % 60).padStart(2, "0")}`;
}
setInterval(tick, 500);

function control(command, note) {
  if (view.socket) view.socket.send(JSON.stringify({ command: command, note: note || "" }));
}
for (const name of ["pause", "resume", "stop", "rest"]) $(name).onclick = () => control(name);
$("marker").onclick = () => { control("marker", $("note").value); $("note").value = ""; };

function connect() {
  const scheme = location.protocol === "https:" ? "wss://" : "ws://";
  const socket = new WebSocket(`${scheme}${location.host}/ws/console?token=${encodeURIComponent(token)}`);
  socket.onopen = () => { view.socket = socket; $("link").textContent = "live"; };
  socket.onmessage = (event) => show(JSON.parse(event.data));
  socket.onclose = () => { view.socket = null; $("link").textContent = "disconnected; trying again…"; setTimeout(connect, 1000); };
}
connect();
