"""The live view's page: one HTML document, its script inline (nothing fetched but its websocket).

Vehicles are SVG groups ``g.vehicle[data-agent=ID]`` (heading arrow, R_min
circle; the trail beside) carrying their position in data-x, data-y; edges
are coloured from green (no delay) to red (the loss horizon) and dashed red
for a second after a lost plan; ``window.viewStats.updates`` counts the
snapshots received. The fault controls (``#faults``) show only when the view
can seal requests with the run's key; else ``#faults-off`` says why.
"""

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>dnmpc live view</title><link rel="icon" href="data:,">
<style>
body{font:14px system-ui,sans-serif;margin:0;display:flex;height:100vh;color:#222}
#left{flex:1;display:flex;flex-direction:column}#top{padding:.5em 1em;background:#f3f3f3;display:flex;gap:2em}
#world{flex:1;background:#fff}#side{width:25em;padding:.5em 1em;overflow:auto;border-left:1px solid #ddd}
table{border-collapse:collapse;width:100%}td,th{padding:.15em .4em;text-align:right}th{text-align:left}
.optimal{color:#2e7d32}.fallback{color:#c62828;font-weight:600}button{margin:.15em}
.vehicle polygon{stroke:#000;stroke-width:.02}.rmin{fill:none;stroke-dasharray:.6 .4;stroke-width:.08}
.trail{fill:none;stroke-width:.12;opacity:.5}#log{font-size:12px;color:#555;white-space:pre-wrap}
</style></head><body>
<div id="left"><div id="top"><span>t <b id="t">-</b> s</span><span>real-time factor <b id="rtf">-</b></span>
<span>min separation <b id="sep">-</b> (R<sub>min</sub> <b id="rmin">-</b>)</span>
<span>updates/s <b id="rate">-</b></span><span id="conn">connecting</span></div>
<svg id="world" xmlns="http://www.w3.org/2000/svg" preserveAspectRatio="xMidYMid meet">
<g id="flip" transform="scale(1,-1)"><g id="edges"></g><g id="trails"></g><g id="vehicles"></g></g></svg></div>
<div id="side"><h3>Agents</h3><table><thead><tr><th>agent</th><th>status</th><th>solve ms</th>
<th>codec err</th></tr></thead><tbody id="agents"></tbody></table>
<h3>Links</h3><table><thead><tr><th>link</th><th>delay s</th><th>delivered</th><th>lost</th></tr></thead>
<tbody id="links"></tbody></table>
<h3>Faults</h3><p id="faults-off" hidden></p><div id="faults" hidden><div id="buttons"></div>
<div><select id="cut"></select><button id="cut-link">cut link 2 s</button>
<button id="stall" data-action="stall_supervisor">stall supervisor 2 s</button></div></div><div id="log"></div></div>
<script>
"use strict";
const NS = "http://www.w3.org/2000/svg", COLOURS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00",
  "#00838f", "#5d4037", "#ad1457"];
window.viewStats = {updates: 0, last: null};
const $ = id => document.getElementById(id);
function el(tag, attrs, parent) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
function fault(body) {
  fetch("/fault", {method: "POST", headers: {"content-type": "application/json"}, body: JSON.stringify(body)})
    .then(r => r.json()).then(j => { $("log").textContent = JSON.stringify(j) + "\\n" + $("log").textContent; });
}
function button(text, body) {
  const b = document.createElement("button");
  b.textContent = text;
  b.dataset.action = body.action;
  b.onclick = () => fault(body);
  $("buttons").appendChild(b);
}
$("stall").onclick = () => fault({action: "stall_supervisor", seconds: 2.0});
$("cut-link").onclick = () => { const [a, b] = $("cut").value.split(">").map(Number);
  fault({action: "cut_link", id: a, to: b, seconds: 2.0}); };
const vehicles = {}, edges = {};
let box = null;
function vehicle(id, k, rmin) {
  const c = COLOURS[k % COLOURS.length];
  const trail = el("polyline", {class: "trail", stroke: c, "data-trail": id}, $("trails"));
  const g = el("g", {class: "vehicle", "data-agent": id}, $("vehicles"));
  if (rmin) el("circle", {class: "rmin", r: rmin, stroke: c}, g);
  el("polygon", {points: "1.6,0 -1,0.9 -0.6,0 -1,-0.9", fill: c}, g);
  button(`kill agent ${id}`, {action: "kill_agent", id: Number(id)});
  button(`restart agent ${id}`, {action: "restart_agent", id: Number(id)});
  button(`isolate agent ${id} 2 s`, {action: "partition", id: Number(id), seconds: 2.0});
  return vehicles[id] = {g, trail};
}
function fit(s) {
  let xs = [], ys = [];
  for (const a of Object.values(s.agents)) for (const [x, y] of a.trail) { xs.push(x); ys.push(y); }
  if (!xs.length) return;
  const pad = (s.r_min || 5) * 1.5, x0 = Math.min(...xs) - pad, x1 = Math.max(...xs) + pad;
  const y0 = Math.min(...ys) - pad, y1 = Math.max(...ys) + pad;
  box = [x0, -y1, x1 - x0, y1 - y0];
  $("world").setAttribute("viewBox", box.join(" "));
}
function colour(delay, horizon) {
  const f = Math.max(0, Math.min(1, (delay || 0) / horizon));
  return `hsl(${Math.round(120 * (1 - f))},80%,40%)`;
}
function draw(s) {
  $("faults").hidden = !s.faults;  // no run key: the supervisor would refuse every request
  $("faults-off").hidden = s.faults;
  $("faults-off").textContent = s.faults_off || "";
  $("t").textContent = s.t.toFixed(2);
  $("rtf").textContent = s.rtf == null ? "-" : s.rtf.toFixed(2);
  $("sep").textContent = s.min_separation == null ? "-" : s.min_separation.toFixed(2);
  $("rmin").textContent = s.r_min == null ? "-" : s.r_min;
  const ids = Object.keys(s.agents);
  ids.forEach((id, k) => {
    const a = s.agents[id], v = vehicles[id] || vehicle(id, k, s.r_min);
    v.g.setAttribute("transform", `translate(${a.x},${a.y}) rotate(${a.theta * 180 / Math.PI})`);
    v.g.dataset.x = a.x; v.g.dataset.y = a.y; v.g.dataset.source = a.source;
    v.trail.setAttribute("points", a.trail.map(p => p.join(",")).join(" "));
  });
  fit(s);
  const rows = ids.map(id => { const a = s.agents[id], ok = a.source === "optimal";
    return `<tr data-agent="${id}"><th>${id}</th><td class="${ok ? "optimal" : "fallback"}">${a.source || "-"}</td>` +
      `<td>${a.solve_ms == null ? "-" : a.solve_ms.toFixed(2)}</td>` +
      `<td>${a.codec_error == null ? "-" : a.codec_error.toExponential(1)}</td></tr>`; });
  $("agents").innerHTML = rows.join("");
  const links = [];
  for (const e of s.edges) {
    const key = `${e.from}>${e.to}`, a = s.agents[e.from], b = s.agents[e.to];
    if (!edges[key]) {
      edges[key] = el("line", {class: "edge", "data-edge": key, "stroke-width": 0.25}, $("edges"));
      const o = document.createElement("option"); o.value = key; o.textContent = `${e.from} -> ${e.to}`;
      $("cut").appendChild(o);
    }
    const lost = e.last_lost_t != null && s.t - e.last_lost_t < 1.0 + s.horizon;
    if (a && b) {  // the two directions side by side: offset along the normal
      const dx = b.x - a.x, dy = b.y - a.y, n = Math.hypot(dx, dy) || 1, ox = -dy / n * 0.4, oy = dx / n * 0.4;
      const line = edges[key];
      line.setAttribute("x1", a.x + ox); line.setAttribute("y1", a.y + oy);
      line.setAttribute("x2", b.x + ox); line.setAttribute("y2", b.y + oy);
      line.setAttribute("stroke", lost ? "#d50000" : colour(e.delay, s.horizon));
      line.setAttribute("stroke-dasharray", lost ? "0.8 0.5" : "none");
    }
    links.push(`<tr><th>${e.from} &rarr; ${e.to}</th><td>${e.delay == null ? "-" : e.delay.toFixed(2)}</td>` +
      `<td>${e.delivered}</td><td>${e.lost}</td></tr>`);
  }
  $("links").innerHTML = links.join("");
  window.viewStats.updates += 1;
  window.viewStats.last = s;
}
let count = 0;
setInterval(() => { const n = window.viewStats.updates; $("rate").textContent = n - count; count = n; }, 1000);
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { $("conn").textContent = "live"; };
  ws.onmessage = ev => draw(JSON.parse(ev.data));
  ws.onclose = () => { $("conn").textContent = "disconnected"; setTimeout(connect, 1000); };
}
connect();
</script></body></html>
"""
