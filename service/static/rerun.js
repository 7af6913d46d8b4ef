// The Rerun web viewer (rerun-notebook's widget.js and its Wasm, served by this service)
// opened on the run's recording. widget.js is an anywidget module: it is given a model
// object with the values the notebook would have sent (the recording's URL, the size).
const root = document.getElementById("rerun");
const values = { _url: new URL(root.dataset.recording, location.href).toString(), _width: "100%",
                 _height: "720px", _panel_states: null, _theme: null, _fallback_token: null };
const model = {
  get: (key) => values[key],
  on: () => {},
  send: (msg) => { if (msg === "ready") root.dataset.ready = "1"; },
};
const widget = (await import(root.dataset.viewer)).default;
root.style.height = values._height;
widget.render({ model, el: root });
root.dataset.started = "1";
