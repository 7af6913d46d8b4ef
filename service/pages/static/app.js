// Beacon Lab pages: training curves with uPlot (vendored), polled while a run trains.
// No inline scripts (the pages' CSP forbids them): everything reads data- attributes.
"use strict";

const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"];

function positive(values, log) {
  return log ? values.map((v) => (v > 0 ? v : null)) : values;
}

function faded(colour) {
  return colour + "33";  // the band: the line's colour, 20 % opaque
}

// one chart: [{label, iteration, value, lo?, hi?}] over iteration, on a log axis when asked;
// a line with lo and hi is drawn with its band (mean ± std of a configuration's runs)
function draw(el, lines, log) {
  const present = lines.filter((l) => l.iteration.length > 0);
  el.dataset.points = String(present.reduce((n, l) => n + l.iteration.length, 0));
  el.dataset.bands = String(present.filter((l) => l.lo).length);
  if (!present.length) {
    el.hidden = true;
    return;
  }
  el.hidden = false;
  const columns = [], series = [{ label: "iteration" }], bands = [];
  present.forEach((l, i) => {
    const colour = COLOURS[i % COLOURS.length];
    columns.push([l.iteration, positive(l.value, log)]);
    series.push({ label: l.label, stroke: colour, width: 1.5, spanGaps: true });
    if (l.lo) {
      columns.push([l.iteration, positive(l.hi, log)], [l.iteration, positive(l.lo, log)]);
      series.push({ label: `${l.label} + std`, stroke: faded(colour), width: 0.5, spanGaps: true, edge: true },
                  { label: `${l.label} − std`, stroke: faded(colour), width: 0.5, spanGaps: true, edge: true });
      bands.push({ series: [series.length - 2, series.length - 1], fill: faded(colour) });
    }
  });
  const data = uPlot.join(columns);
  const shape = series.map((x) => x.label).join("|");
  const width = Math.max(280, el.clientWidth || 420);
  if (el._uplot && el._shape === shape) {
    el._uplot.setData(data);
    return;
  }
  if (el._uplot) el._uplot.destroy();
  const opts = {
    title: el.dataset.title, width, height: 220,
    scales: { x: { time: false }, y: log ? { distr: 3 } : {} },
    axes: [{ label: "iteration" }, {}],
    series, bands,
  };
  el._uplot = new uPlot(opts, data, el);
  // a band's two edges are drawn, not listed: the legend names each line once
  const rows = el._uplot.root.querySelectorAll(".u-legend .u-series");
  series.forEach((x, i) => { if (x.edge && rows[i]) rows[i].style.display = "none"; });
  el._shape = shape;
  el._lines = present;
}

// the runs of each configuration (root.dataset.groups: run id -> its configuration's label)
// as one line, the mean over its runs at the iterations they share, with mean ± std as a band
function bandLines(docs, name, groups) {
  const byGroup = new Map();
  for (const d of docs) {
    const s = d.series[name];
    if (!s || !s.iteration.length) continue;
    const g = groups[String(d.id)] || `run ${d.id}`;
    if (!byGroup.has(g)) byGroup.set(g, []);
    byGroup.get(g).push(s);
  }
  const out = [];
  for (const [g, list] of byGroup) {
    const maps = list.map((s) => new Map(s.iteration.map((it, i) => [it, s.value[i]])));
    const shared = list[0].iteration.filter((it) => maps.every((m) => m.get(it) !== undefined && m.get(it) !== null));
    const value = [], lo = [], hi = [];
    for (const it of shared) {
      const vs = maps.map((m) => m.get(it));
      const mean = vs.reduce((a, b) => a + b, 0) / vs.length;
      const sd = vs.length > 1 ? Math.sqrt(vs.reduce((a, b) => a + (b - mean) ** 2, 0) / (vs.length - 1)) : 0;
      value.push(mean); lo.push(mean - sd); hi.push(mean + sd);
    }
    const label = `${g} (${list.length} run${list.length > 1 ? "s" : ""})`;
    out.push(list.length > 1 ? { label: `${label}: mean ± std`, iteration: shared, value, lo, hi }
                             : { label, iteration: list[0].iteration, value: list[0].value });
  }
  return out;
}

async function fetchJson(url) {
  const res = await fetch(url, { credentials: "same-origin", headers: { Accept: "application/json" } });
  if (!res.ok) throw new Error(`${url}: ${res.status}`);
  return res.json();
}

function chartsOf(root) {
  return Array.from(root.querySelectorAll(".chart"));
}

async function runCharts(root) {
  const live = root.dataset.live === "1";
  let doc;
  try {
    doc = await fetchJson(root.dataset.history);
  } catch (err) {
    console.warn(err);
    setTimeout(() => runCharts(root), 5000);
    return;
  }
  let drawn = 0;
  for (const el of chartsOf(root)) {
    const names = el.dataset.series.split(",");
    const lines = names.map((n) => ({ label: n, ...(doc.series[n] || { iteration: [], value: [] }) }));
    draw(el, lines, el.dataset.log === "1");
    drawn += Number(el.dataset.points);
  }
  const empty = root.querySelector("#charts-empty");
  if (empty) empty.hidden = drawn > 0;
  root.dataset.state = doc.state;
  root.dataset.loaded = String(Number(root.dataset.loaded || 0) + 1);
  if (live && !doc.final) setTimeout(() => runCharts(root), 2000);
}

async function compareCharts(root) {
  const ids = root.dataset.compare.split(",");
  const docs = await Promise.all(ids.map((id) => fetchJson(`${root.dataset.historyBase}${id}/history.json`)));
  const groups = root.dataset.groups ? JSON.parse(root.dataset.groups) : {};
  const banded = Object.values(groups).some((g, i, all) => all.indexOf(g) !== i);  // a configuration with 2+ runs
  const toggle = root.querySelector("#each-run");
  if (toggle) toggle.closest("label").hidden = !banded;
  function redraw() {
    const each = !banded || (toggle && toggle.checked);
    root.dataset.view = each ? "runs" : "bands";
    for (const el of chartsOf(root)) {
      const name = el.dataset.series;
      const lines = each
        ? docs.map((d) => ({ label: `run ${d.id}`, ...(d.series[name] || { iteration: [], value: [] }) }))
        : bandLines(docs, name, groups);
      draw(el, lines, el.dataset.log === "1");
    }
  }
  if (toggle) toggle.addEventListener("change", redraw);
  redraw();
  root.dataset.loaded = "1";
}

// a learned placement's snapshots: the slider redraws the plan's beacons at each one
async function snapshots(root) {
  const doc = await fetchJson(root.dataset.url);
  const shots = doc.snapshots || [];
  const colours = JSON.parse(root.dataset.colours);
  const height = Number(root.dataset.height), radius = root.dataset.radius, stroke = root.dataset.stroke;
  const group = document.querySelector("#placement svg g.beacons");
  const slider = root.querySelector("#snapshot-slider");
  const label = root.querySelector("#snapshot-label");
  const ns = "http://www.w3.org/2000/svg";
  const final = Array.from(group.childNodes);  // the run's final placement, as the page drew it
  function show(i) {
    root.dataset.shown = String(i);
    if (i === shots.length) {
      group.replaceChildren(...final);
      label.textContent = `final placement: ${final.length} beacons (drag for the ${shots.length} snapshots)`;
      return;
    }
    const shot = shots[i];
    group.replaceChildren(...shot.beacons.map((b) => {
      const c = document.createElementNS(ns, "circle");
      c.setAttribute("cx", b.x);
      c.setAttribute("cy", height - b.y);
      c.setAttribute("r", radius);
      c.setAttribute("fill", colours[b.channel] || "#888");
      c.setAttribute("stroke", "#000");
      c.setAttribute("stroke-width", stroke / 2);
      return c;
    }));
    label.textContent = `iteration ${shot.iteration}: ${shot.beacons.length} beacons (snapshot ${i + 1} of ${shots.length})`;
  }
  if (!shots.length) { label.textContent = "no snapshots"; return; }
  slider.max = String(shots.length);
  slider.value = slider.max;
  slider.disabled = false;
  slider.addEventListener("input", () => show(Number(slider.value)));
  show(shots.length);
}

document.addEventListener("DOMContentLoaded", () => {
  const shots = document.getElementById("snapshots");
  if (shots) snapshots(shots);
  const charts = document.getElementById("charts");
  if (charts && charts.dataset.history) runCharts(charts);
  if (charts && charts.dataset.compare) compareCharts(charts);
});
