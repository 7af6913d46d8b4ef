// Beacon Lab pages: training curves with uPlot (vendored), polled while a run trains.
// No inline scripts (the pages' CSP forbids them): everything reads data- attributes.
"use strict";

const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"];

function positive(values, log) {
  return log ? values.map((v) => (v > 0 ? v : null)) : values;
}

// one chart: [{label, iteration, value}] over iteration, on a log axis when asked
function draw(el, lines, log) {
  const present = lines.filter((l) => l.iteration.length > 0);
  el.dataset.points = String(present.reduce((n, l) => n + l.iteration.length, 0));
  if (!present.length) {
    el.hidden = true;
    return;
  }
  el.hidden = false;
  const data = uPlot.join(present.map((l) => [l.iteration, positive(l.value, log)]));
  const width = Math.max(280, el.clientWidth || 420);
  if (el._uplot && el._uplot.series.length === present.length + 1) {
    el._uplot.setData(data);
    return;
  }
  if (el._uplot) el._uplot.destroy();
  const opts = {
    title: el.dataset.title, width, height: 220,
    scales: { x: { time: false }, y: log ? { distr: 3 } : {} },
    axes: [{ label: "iteration" }, {}],
    series: [{ label: "iteration" }, ...present.map((l, i) => ({
      label: l.label, stroke: COLOURS[i % COLOURS.length], width: 1.5, spanGaps: true,
    }))],
  };
  el._uplot = new uPlot(opts, data, el);
  el._lines = present;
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
  for (const el of chartsOf(root)) {
    const name = el.dataset.series;
    const lines = docs.map((d) => ({ label: `run ${d.id}`, ...(d.series[name] || { iteration: [], value: [] }) }));
    draw(el, lines, el.dataset.log === "1");
  }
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
