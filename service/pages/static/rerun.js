// The Rerun web viewer (rerun-notebook's widget.js and its Wasm, served by this service) on a
// recording of this site. widget.js is an anywidget module: it is given a model object with
// what a notebook would send. The recording is fetched here, with the page's sign-in cookie
// (the viewer's own fetch sends no credentials), and handed over as bytes once the viewer
// is ready, as the notebook does with its "rrd" messages.
const root = document.getElementById("rerun");
const values = { _url: null, _width: "auto", _height: 720, _panel_states: null, _theme: null,
                 _fallback_token: null };
const handlers = {};
const model = {
  get: (key) => values[key],
  on: (event, handler) => { handlers[event] = handler; },
  send: (msg) => { if (msg === "ready") ready(); },
};

async function ready() {
  root.dataset.ready = "1";
  try {
    const res = await fetch(root.dataset.recording, { credentials: "same-origin" });
    if (!res.ok) throw new Error(`${root.dataset.recording}: ${res.status}`);
    const bytes = new Uint8Array(await res.arrayBuffer());
    handlers["msg:custom"]({ type: "rrd" }, [bytes]);
    root.dataset.loaded = String(bytes.length);
  } catch (err) {
    root.dataset.error = String(err);
    const p = document.createElement("p");
    p.className = "error";
    p.textContent = `The recording could not be loaded: ${err}`;
    root.before(p);
  }
}

const widget = (await import(root.dataset.viewer)).default;
root.style.height = `${values._height}px`;
widget.render({ model, el: root });
root.dataset.started = "1";
