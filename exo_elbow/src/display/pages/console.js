// The pages' one script: the event stream of the session, and the drawing both pages share.
// No framework, no build step. Every page keeps what it drew in `window.shown` (bounded), so
// that what it showed, and when, can be read back.
"use strict";

const SHOWN_MAX = 20000;

// Opens the session's event stream; `on(event)` gets each one. EventSource reconnects by
// itself; every stream starts with a "resync" and the session's state so far.
function connect(on, onStatus) {
  const source = new EventSource("/events");
  source.onopen = () => onStatus && onStatus(true);
  source.onerror = () => onStatus && onStatus(false);
  source.onmessage = (m) => {
    let e;
    try { e = JSON.parse(m.data); } catch (_) { return; }
    on(e);
  };
  return source;
}

// The wall clock (ms since the epoch) at which this page draws: the session's ticks carry the
// same clock's time, so the difference is how late the page shows them.
function nowMs() { return performance.timeOrigin + performance.now(); }

function remember(list, item) {
  list.push(item);
  if (list.length > SHOWN_MAX) list.splice(0, list.length - SHOWN_MAX);
}

// The joint's geometry on screen, the simulator's: seen from the side with the wearer facing
// right, the elbow at (cx, cy), the upper arm hanging, the forearm at the flexion angle from
// hanging straight down (0°), lifted forward and up as the elbow flexes.
function armPoint(cx, cy, r, deg) {
  const a = deg * Math.PI / 180;
  return [cx + r * Math.sin(a), cy + r * Math.cos(a)];
}

// A rolling plot of the last `seconds` of some series on a canvas (`grow`: its top grows to
// fit the data).
class Trace {
  constructor(canvas, series, range, seconds) {
    this.canvas = canvas; this.series = series; this.range = range; this.seconds = seconds;
    this.points = [];
  }
  push(t, values) {
    this.points.push([t, values]);
    const from = t - this.seconds;
    while (this.points.length && this.points[0][0] < from) this.points.shift();
  }
  draw() {
    const c = this.canvas, g = c.getContext("2d");
    const w = c.width = c.clientWidth, h = c.height = c.clientHeight;
    g.clearRect(0, 0, w, h);
    if (!this.points.length) return;
    let [lo, hi] = this.range;
    if (this.grow) {
      // Grows to fit what it shows (an EMG envelope can reach far above its usual range).
      for (const [, v] of this.points) for (const value of v) if (value > hi / 1.1) hi = 1.1 * value;
    }
    const t1 = this.points[this.points.length - 1][0], t0 = t1 - this.seconds;
    const x = (t) => (t - t0) / this.seconds * w;
    const y = (v) => h - (v - lo) / (hi - lo) * h;
    g.strokeStyle = "#333"; g.lineWidth = 1;
    for (let k = 0; k <= 4; k++) { const yy = k * h / 4; g.beginPath(); g.moveTo(0, yy); g.lineTo(w, yy); g.stroke(); }
    g.fillStyle = "#888"; g.font = "11px sans-serif";
    g.fillText(hi.toFixed(hi < 2 ? 2 : 0), 2, 11); g.fillText(lo.toFixed(lo < 2 && lo > -2 ? 2 : 0), 2, h - 2);
    this.series.forEach((s, i) => {
      g.strokeStyle = s.color; g.lineWidth = s.width || 1.5; g.setLineDash(s.dash || []);
      g.beginPath();
      let started = false;
      for (const [t, v] of this.points) {
        const value = v[i];
        if (value === null || value === undefined) { started = false; continue; }
        if (!started) { g.moveTo(x(t), y(value)); started = true; } else g.lineTo(x(t), y(value));
      }
      g.stroke();
    });
    g.setLineDash([]);
  }
}
