"""The operator page of ``engage serve`` (``GET /``): what the robot has learned, live.

One self-contained HTML document -- its style and script inline, no fonts, images or scripts
from anywhere else -- that asks its own server for data and draws it as inline SVG:

* a header: strategy, scenario, day, trials, success rate, events, pending approaches;
* one small chart per waiting position: the success surface at the current time (the posterior
  mean over the distance domain, y in [0, 1], with its shaded 95% band ``mean -/+ 1.96 std``);
* the policy through the day: which position and distance the posterior mean prefers at each
  time of day (coloured by position), the best mean on a second axis, the current time, and the
  last position decision with its branch;
* today's counts per position: approaches, successes, failures, abandoned, pending;
* the arrivals: the arrival rate by time of day learned from the robot's people
  (``GET arrivals``, :mod:`engage.robot.traffic`) with its 95% band, the people a day, and
  whether the positions (and weekdays and weekends) agree with one rate.

It polls ``GET healthz`` every 2 s and fetches ``GET surface`` and ``GET arrivals`` (and
redraws) whenever the number of events changed, so it follows the robot as outcomes arrive.
Opened as ``/?token=...`` (a service that needs a token), it sends the token with each of its
requests. Its URLs are relative, so it also works behind a reverse proxy that serves it under
a path. :data:`CONTENT_SECURITY_POLICY` (sent
with the page) lets the browser load nothing but this document and fetch only from its server.

The position colours are those of the figures (:data:`engage.plots.style.POSITION_COLOURS`),
repeated here because the service does not load matplotlib.
"""

from __future__ import annotations

import base64
import hashlib

__all__ = ["CONTENT_SECURITY_POLICY", "PAGE_HTML"]

_STYLE = """
:root { --ink: #1d2433; --muted: #5b6475; --line: #d9dde5; --panel: #ffffff; --bg: #f3f5f8;
  --accent: #2c5aa0; font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }
* { box-sizing: border-box; }
body { margin: 0; background: var(--bg); color: var(--ink); font-size: 14px; }
header { background: var(--ink); color: #fff; padding: 10px 20px; display: flex;
  align-items: center; gap: 24px; flex-wrap: wrap; }
header h1 { font-size: 18px; margin: 0; font-weight: 600; letter-spacing: .2px; }
dl.facts { display: flex; gap: 18px; margin: 0; flex-wrap: wrap; }
dl.facts div { display: flex; flex-direction: column; }
dl.facts dt { font-size: 11px; text-transform: uppercase; letter-spacing: .6px; color: #b9c2d3; }
dl.facts dd { margin: 0; font-size: 15px; font-weight: 600; font-variant-numeric: tabular-nums; }
#connection { margin-left: auto; font-size: 12px; color: #b9c2d3; }
#connection.down { color: #ffb4a8; font-weight: 600; }
main { padding: 14px 20px 20px; display: grid; gap: 14px; }
section { background: var(--panel); border: 1px solid var(--line); border-radius: 6px;
  padding: 10px 14px 12px; }
h2 { font-size: 15px; margin: 0 0 8px; font-weight: 600; }
h3 { font-size: 13px; margin: 0 0 2px; font-weight: 600; }
.note { color: var(--muted); font-size: 12px; margin: 4px 0 0; }
#surfaces .cards { display: grid; grid-template-columns: repeat(auto-fit, minmax(250px, 1fr));
  gap: 12px; }
.card { border: 1px solid var(--line); border-radius: 4px; padding: 6px 8px 4px; }
.card .sub { color: var(--muted); font-size: 12px; }
.lower { display: grid; grid-template-columns: minmax(0, 1.2fr) minmax(0, 1fr); gap: 14px; }
svg { display: block; width: 100%; height: auto; }
svg text { font-size: 11px; fill: var(--muted); }
svg .axis { stroke: #9aa3b2; stroke-width: 1; }
svg .grid { stroke: #eceff4; stroke-width: 1; }
svg .now { stroke: var(--ink); stroke-width: 1; stroke-dasharray: 4 3; }
svg text.label { fill: var(--ink); }
table { border-collapse: collapse; width: 100%; font-variant-numeric: tabular-nums;
  font-size: 12.5px; }
caption { text-align: left; color: var(--muted); font-size: 12px; padding-bottom: 6px; }
th, td { padding: 5px 5px; border-bottom: 1px solid var(--line); text-align: right; }
th:first-child, td:first-child { text-align: left; }
tbody th, tfoot th { white-space: nowrap; font-weight: 600; }
thead th { font-size: 11px; color: var(--muted); font-weight: 600; vertical-align: bottom; }
tfoot th, tfoot td { font-weight: 700; border-bottom: none; }
.swatch { display: inline-block; width: 10px; height: 10px; border-radius: 2px;
  margin-right: 6px; vertical-align: baseline; }
.legend { display: flex; gap: 14px; flex-wrap: wrap; font-size: 12px; color: var(--muted);
  margin-top: 4px; }
.empty { color: var(--muted); font-style: italic; padding: 30px 0; text-align: center; }
"""

_SCRIPT = """
"use strict";
const COLOURS = ["#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860"];
const SVG = "http://www.w3.org/2000/svg";
const colour = (p) => COLOURS[(p - 1) % COLOURS.length];
const fmt = (x, d = 2) => (x === null || x === undefined ? "\\u2013" : Number(x).toFixed(d));
const pct = (x, d = 1) =>
  x === null || x === undefined ? "\\u2013" : (100 * x).toFixed(d) + "\\u00a0%";
let shownEvents = null;
let busy = false;

function el(tag, attrs = {}, text) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}
function html(tag, attrs = {}, text) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}
function ticks(lo, hi, n) {
  // round values (steps of 1, 2, 2.5 or 5 times a power of ten), about n intervals
  const raw = (hi - lo) / n, power = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * power).find((s) => s >= raw * 0.999);
  const out = [];
  for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + 1e-9 * step; v += step) {
    out.push(+v.toFixed(10));
  }
  return out;
}
function frame(svg, box, xs, ys, xlabel, ylabel, ydigits = null) {
  const { x0, x1, y0, y1, sx, sy } = box;
  for (const y of ys) {
    svg.append(el("line", { class: "grid", x1: x0, x2: x1, y1: sy(y), y2: sy(y) }));
    svg.append(el("text", { x: x0 - 5, y: sy(y) + 3.5, "text-anchor": "end" },
      ydigits === null ? String(+y.toFixed(2)) : fmt(y, ydigits)));
  }
  for (const x of xs) {
    svg.append(el("text", { x: sx(x), y: y0 + 14, "text-anchor": "middle" }, +x.toFixed(1)));
  }
  svg.append(el("line", { class: "axis", x1: x0, x2: x1, y1: y0, y2: y0 }));
  svg.append(el("line", { class: "axis", x1: x0, x2: x0, y1: y0, y2: y1 }));
  svg.append(el("text", { x: (x0 + x1) / 2, y: y0 + 28, "text-anchor": "middle" }, xlabel));
  const mid = (y0 + y1) / 2;
  svg.append(el("text", { x: 10, y: mid, "text-anchor": "middle",
    transform: `rotate(-90 10 ${mid})` }, ylabel));
}
function scales(w, h, left, right, top, bottom, xlo, xhi, ylo, yhi) {
  const x0 = left, x1 = w - right, y0 = h - bottom, y1 = top;
  const sx = (x) => x0 + ((x - xlo) / (xhi - xlo)) * (x1 - x0);
  const sy = (y) => y0 - ((Math.min(Math.max(y, ylo), yhi) - ylo) / (yhi - ylo)) * (y0 - y1);
  return { x0, x1, y0, y1, sx, sy };
}

function surfaceCard(pos, surface) {
  const card = html("div", { class: "card", "data-position": pos.position });
  card.append(html("h3", {}, `${pos.position} \\u00b7 ${pos.name}`));
  if (!surface.model) {
    card.append(html("p", { class: "empty" }, "no model"));
    return card;
  }
  const w = 300, h = 170;
  const d = pos.distance_m;
  const box = scales(w, h, 46, 10, 10, 34, d[0], d[d.length - 1], 0, 1);
  const at = d.indexOf(pos.best_distance_m);
  const half = surface.z * pos.std[at];
  const best = `best ${fmt(pos.best_mean)} \\u00b1 ${fmt(half)} at ` +
    `${fmt(pos.best_distance_m, 1)} m`;
  const label = `Success probability at position ${pos.position} (${pos.name}) at ` +
    `${fmt(surface.time_h)} h against approach distance: posterior mean with its 95% band; ` +
    `${best}; ${pos.trials} trials.`;
  const svg = el("svg", { viewBox: `0 0 ${w} ${h}`, role: "img", "aria-label": label,
    class: "surface-chart", "data-position": pos.position });
  svg.append(el("title", {}, label));
  frame(svg, box, ticks(d[0], d[d.length - 1], 5), [0, 0.25, 0.5, 0.75, 1],
    "distance (m)", "P(success)");
  const upper = d.map((x, i) => `${box.sx(x)},${box.sy(pos.high[i])}`);
  const lower = d.map((x, i) => `${box.sx(x)},${box.sy(pos.low[i])}`).reverse();
  svg.append(el("polygon", { points: upper.concat(lower).join(" "), fill: colour(pos.position),
    "fill-opacity": 0.18, stroke: "none", class: "band" }));
  svg.append(el("polyline", { points: d.map((x, i) => `${box.sx(x)},${box.sy(pos.mean[i])}`)
    .join(" "), fill: "none", stroke: colour(pos.position), "stroke-width": 2, class: "mean" }));
  svg.append(el("circle", { cx: box.sx(pos.best_distance_m), cy: box.sy(pos.best_mean), r: 3.5,
    fill: colour(pos.position) }));
  card.append(svg);
  card.append(html("div", { class: "sub" }, `${best} \\u00b7 ${pos.trials} trials`));
  return card;
}

function renderSurfaces(surface) {
  const box = document.querySelector("#surfaces .cards");
  const title = document.getElementById("surfaces-title");
  title.textContent = `Success surfaces at ${fmt(surface.time_h)} h` +
    (surface.day === null ? "" : ` (day ${surface.day})`);
  box.replaceChildren(...surface.positions.map((p) => surfaceCard(p, surface)));
  document.getElementById("surfaces-note").textContent = surface.model
    ? `Posterior mean (line) and 95% band (mean \\u00b1 ${surface.z} std, shaded, drawn ` +
      "inside [0, 1]) of each position's success probability over the approach distance; the " +
      "dot is its best distance."
    : surface.reason;
}

function renderPolicy(policy, surface) {
  const holder = document.getElementById("policy-chart");
  const note = document.getElementById("policy-note");
  const last = policy.last_decision;
  note.textContent = last
    ? `Last position decision: ${last.decision_id} at ${fmt(last.time_h)} h \\u2192 position ` +
      `${last.position} (${last.branch}, probability ${fmt(last.probability)}).`
    : "No position decision yet today.";
  if (!policy.model) {
    holder.replaceChildren(html("p", { class: "empty" }, policy.reason));
    return;
  }
  const t = policy.time_h, w = 720, h = 250;
  const dlo = surface.positions[0].distance_m[0];
  const dhi = surface.positions[0].distance_m.at(-1);
  const box = scales(w, h, 44, 44, 26, 36, t[0], t.at(-1), dlo, dhi);
  const label = "Policy through the day: the position and approach distance the posterior " +
    "mean prefers at each time of day, coloured by position, with the best mean (dashed, " +
    `right axis); now is ${fmt(policy.now_h)} h.`;
  const svg = el("svg", { viewBox: `0 0 ${w} ${h}`, role: "img", "aria-label": label,
    id: "policy-svg" });
  svg.append(el("title", {}, label));
  frame(svg, box, ticks(t[0], t.at(-1), 7), ticks(dlo, dhi, 5), "time of day (h)",
    "distance (m)", 1);
  const step = (box.sx(t[1]) - box.sx(t[0]));
  t.forEach((x, i) => {
    const strip = el("rect", { x: box.sx(x) - step / 2, y: 6, width: step + 0.5, height: 12,
      fill: colour(policy.position[i]), class: "strip" });
    strip.append(el("title", {}, `${fmt(x)} h: position ${policy.position[i]}, ` +
      `${fmt(policy.distance_m[i], 1)} m, mean ${fmt(policy.mean[i])}`));
    svg.append(strip);
  });
  const sm = (m) => box.y0 - Math.min(Math.max(m, 0), 1) * (box.y0 - box.y1);
  svg.append(el("polyline", { points: t.map((x, i) => `${box.sx(x)},${sm(policy.mean[i])}`)
    .join(" "), fill: "none", stroke: "#7b8494", "stroke-width": 1.5,
    "stroke-dasharray": "5 3" }));
  for (const m of [0, 0.5, 1]) {
    svg.append(el("text", { x: box.x1 + 5, y: sm(m) + 3.5 }, fmt(m, 1)));
  }
  svg.append(el("text", { x: w - 8, y: (box.y0 + box.y1) / 2, "text-anchor": "middle",
    transform: `rotate(90 ${w - 8} ${(box.y0 + box.y1) / 2})` }, "best mean"));
  t.forEach((x, i) => {
    if (i > 0 && policy.position[i] === policy.position[i - 1]) {
      svg.append(el("line", { x1: box.sx(t[i - 1]), y1: box.sy(policy.distance_m[i - 1]),
        x2: box.sx(x), y2: box.sy(policy.distance_m[i]), stroke: colour(policy.position[i]),
        "stroke-width": 2 }));
    }
  });
  t.forEach((x, i) => svg.append(el("circle", { cx: box.sx(x), cy: box.sy(policy.distance_m[i]),
    r: 3, fill: colour(policy.position[i]), class: "policy-point" })));
  const nx = box.sx(policy.now_h);
  svg.append(el("line", { class: "now", x1: nx, x2: nx, y1: box.y1 - 6, y2: box.y0 }));
  const right = nx > (box.x0 + box.x1) / 2;
  svg.append(el("text", { x: right ? nx - 4 : nx + 4, y: box.y1 + 8, class: "label",
    "text-anchor": right ? "end" : "start" }, "now"));
  holder.replaceChildren(svg);
  const legend = html("div", { class: "legend" });
  for (const p of surface.positions) {
    const item = html("span");
    const sw = html("span", { class: "swatch" });
    sw.style.background = colour(p.position);
    item.append(sw, `${p.position} \\u00b7 ${p.name}`);
    legend.append(item);
  }
  legend.append(html("span", {}, "top bar: the preferred position \\u00b7 dots: its best " +
    "distance \\u00b7 dashed: the best mean (right axis)"));
  holder.append(legend);
}

function renderToday(today) {
  const columns = ["approaches", "successes", "failures", "abandoned", "pending"];
  document.getElementById("today-title").textContent =
    today.day === null ? "Today" : `Today (day ${today.day})`;
  const body = document.querySelector("#today tbody");
  body.replaceChildren(...today.positions.map((row) => {
    const tr = html("tr", { "data-position": row.position });
    const th = html("th", { scope: "row" });
    const sw = html("span", { class: "swatch", "aria-hidden": "true" });
    sw.style.background = colour(row.position);
    th.append(sw, `${row.position} \\u00b7 ${row.name}`);
    tr.append(th, ...columns.map((c) => html("td", { "data-count": c }, row[c])),
      html("td", { "data-count": "success_rate" }, pct(row.success_rate, 0)));
    return tr;
  }));
  const foot = document.querySelector("#today tfoot tr");
  foot.replaceChildren(html("th", { scope: "row" }, "all positions"),
    ...columns.map((c) => html("td", { "data-total": c }, today.totals[c])),
    html("td", { "data-total": "success_rate" }, pct(today.totals.success_rate, 0)));
}

function renderArrivals(a) {
  const holder = document.getElementById("arrivals-chart");
  const note = document.getElementById("arrivals-note");
  const o = a.overall;
  const checks = [["positions", a.position_check], ["weekdays and weekends", a.day_type_check]]
    .filter(([, c]) => c && c.agrees !== null)
    .map(([name, c]) => `${name}: ${c.agrees ? "one rate" : "different rates"} ` +
      `(p = ${fmt(c.p_value, 3)})`);
  note.textContent = `${a.n_arrivals} people seen (${a.n_approached} approached) over ` +
    `${fmt(a.exposure_hours, 1)} h on ${a.n_days} day(s)` +
    (o && a.n_arrivals >= 20 ? `; ${fmt(o.total_per_day.value, 1)} a day (95% ` +
      `${fmt(o.total_per_day.ci_low, 1)}\u2013${fmt(o.total_per_day.ci_high, 1)})` : "") +
    (checks.length ? `. ${checks.join("; ")}.` : ".") +
    (a.notes.length ? ` ${a.notes.join("; ")}.` : "");
  if (!o) {
    holder.replaceChildren(html("p", { class: "empty" }, "No hours watched yet."));
    return;
  }
  const t = o.centres_h, w = 1100, h = 230;
  const top = Math.max(1, ...o.band_high.filter((v) => v !== null && v < 1e3),
    ...o.rate_per_hour);
  const [t0, t1] = o.time_bounds_h;
  const box = scales(w, h, 44, 16, 12, 36, t0, t1, 0, top);
  const label = "Arrivals: the arrival rate per hour by time of day learned from the robot's " +
    "people (line), with its 95% band (shaded).";
  const svg = el("svg", { viewBox: `0 0 ${w} ${h}`, role: "img", "aria-label": label,
    id: "arrivals-svg" });
  svg.append(el("title", {}, label));
  frame(svg, box, ticks(t0, t1, 9), ticks(0, top, 5), "time of day (h)", "people per hour");
  const clip = (v) => Math.min(v === null ? top : v, top);
  const upper = t.map((x, i) => `${box.sx(x)},${box.sy(clip(o.band_high[i]))}`);
  const lower = t.map((x, i) => `${box.sx(x)},${box.sy(clip(o.band_low[i]))}`).reverse();
  svg.append(el("polygon", { points: [...upper, ...lower].join(" "), fill: "#2b4c7e",
    "fill-opacity": 0.18, stroke: "none", class: "band" }));
  svg.append(el("polyline", { points: t.map((x, i) => `${box.sx(x)},${box.sy(o.rate_per_hour[i])}`)
    .join(" "), fill: "none", stroke: "#2b4c7e", "stroke-width": 2, id: "arrivals-rate" }));
  holder.replaceChildren(svg);
}

function renderStatus(status) {
  const facts = { strategy: status.strategy, scenario: status.scenario,
    day: status.day === null ? "\\u2013" : status.day, trials: status.trials,
    "success rate": pct(status.success_rate), pending: status.pending.length,
    events: status.events };
  const dl = document.getElementById("facts");
  dl.replaceChildren(...Object.entries(facts).map(([k, v]) => {
    const div = html("div");
    div.append(html("dt", {}, k), html("dd", { "data-fact": k }, v));
    return div;
  }));
}

function render(data) {
  renderStatus(data.status);
  renderSurfaces(data.surface);
  renderPolicy(data.policy, data.surface);
  renderToday(data.today);
  shownEvents = data.status.events;
  document.body.dataset.events = shownEvents;
}

function connection(ok, text) {
  const c = document.getElementById("connection");
  c.className = ok ? "" : "down";
  c.textContent = text;
}

const token = new URLSearchParams(location.search).get("token");
const query = token ? `?token=${encodeURIComponent(token)}` : "";

async function poll() {
  if (busy) return;
  busy = true;
  try {
    const health = await (await fetch("healthz", { cache: "no-store" })).json();
    if (health.events !== shownEvents) {
      const answer = await fetch("surface" + query, { cache: "no-store" });
      const data = await answer.json();
      if (!answer.ok) throw new Error(data.error || answer.statusText);
      render(data);
      const arrivals = await fetch("arrivals" + query, { cache: "no-store" });
      if (arrivals.ok) renderArrivals(await arrivals.json());
    }
    connection(true, `updated ${new Date().toLocaleTimeString()}`);
  } catch (err) {
    connection(false, `server unreachable (${err.message}); retrying`);
  } finally {
    busy = false;
  }
}
poll();
setInterval(poll, 2000);
"""

_BODY = """
<header>
  <h1>engage &middot; robot operator</h1>
  <dl class="facts" id="facts" aria-label="Learner status"></dl>
  <p id="connection" role="status" aria-live="polite">connecting&hellip;</p>
</header>
<main>
  <section id="surfaces" aria-labelledby="surfaces-title">
    <h2 id="surfaces-title">Success surfaces</h2>
    <div class="cards"></div>
    <p class="note" id="surfaces-note"></p>
  </section>
  <div class="lower">
    <section id="policy" aria-labelledby="policy-title">
      <h2 id="policy-title">Policy through the day</h2>
      <div id="policy-chart"></div>
      <p class="note" id="policy-note"></p>
    </section>
    <section id="today" aria-labelledby="today-title">
      <h2 id="today-title">Today</h2>
      <table>
        <caption>Approaches per position today, by outcome</caption>
        <thead><tr><th scope="col">Position</th><th scope="col">Approaches</th>
          <th scope="col">Successes</th><th scope="col">Failures</th>
          <th scope="col">Abandoned</th><th scope="col">Pending</th>
          <th scope="col">Success rate</th></tr></thead>
        <tbody></tbody>
        <tfoot><tr></tr></tfoot>
      </table>
    </section>
  </div>
  <section id="arrivals" aria-labelledby="arrivals-title">
    <h2 id="arrivals-title">Arrivals</h2>
    <div id="arrivals-chart"></div>
    <p class="note" id="arrivals-note"></p>
  </section>
</main>
"""


def _sha256(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


#: The operator page (one document, nothing loaded from elsewhere).
PAGE_HTML = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>engage robot operator</title>
<link rel="icon" href="data:,">
<style>{_STYLE}</style>
</head>
<body>{_BODY}<script>{_SCRIPT}</script>
</body>
</html>
"""

#: Sent with the page: its own inline style and script only, requests to its own server only.
CONTENT_SECURITY_POLICY = (
    f"default-src 'none'; script-src {_sha256(_SCRIPT)}; style-src {_sha256(_STYLE)}; "
    "connect-src 'self'; img-src data:; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'"
)
