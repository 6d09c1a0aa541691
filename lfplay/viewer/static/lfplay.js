// The page: window.lfplay (the API the tests and later steps drive), the view on screen and its
// mouse controls. The light field is drawn by GLRenderer (gl.js: WebGL2, the kernels'
// algorithm in a fragment shader) and extended where nothing covers it (fill.js); where the
// browser lacks WebGL2 or float render targets, frames come from the server's Player.render
// (/render) and the page says so.
//
// window.lfplay:
//   ready                     a promise, resolved once the first frame's data is loaded
//   setPose({position, look_at, up, fov_y_deg})   or {position, rotation (world_from_camera,
//                             9 numbers row by row or 3 rows)}; world coordinates
//   setTime(t)                seconds (animated assets: frame floor(t * fps), looped)
//   setFocus({focus, aperture_radius, aperture_exponent})   focus "plane", "depth" or a
//                             distance from the rig, as Player.render takes it; null: its default
//   frame({width, height})    a promise of {width, height, data}: RGBA bytes, top row first, the
//                             values lfplay's PNG output writes for the same render
//   stats()                   {renderer: "webgl2" | "server" (what drew the last frame), frame_ms, frames}
//
// Poses and projections are per view (GLRenderer.draw takes one view: origin, rotation,
// intrinsics, size), so a stereo or XR frame is one draw per eye.

import {GLRenderer} from "./gl.js";
import {extend} from "./fill.js";

const C = window.LFPLAY_CONSTANTS;
const params = new URLSearchParams(location.search);
const token = params.get("token");

function url(path, q = {}) {
  const u = new URL(path, location.href);
  for (const [k, v] of Object.entries(q)) u.searchParams.set(k, v);
  if (token) u.searchParams.set("token", token);
  return u.toString();
}

async function get(path, q, kind = "json") {
  const r = await fetch(url(path, q), {credentials: "same-origin"});
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status} ${(await r.text()).trim()}`);
  return kind === "json" ? r.json() : kind === "text" ? r.text() : r.arrayBuffer();
}

// ------------------------------------------------------------------ pose helpers
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.hypot(a[0], a[1], a[2]);

/** world_from_camera (row by row) of a camera at eye looking at target, as lfplay.Pose.look_at. */
export function lookAt(eye, target, up) {
  let f = sub(target, eye);
  const n = norm(f);
  if (!(n > 1e-12 * Math.max(1, ...eye.map(Math.abs)))) throw new Error("look_at: eye and target are the same point");
  f = mul(f, 1 / n);
  const z = mul(f, -1);
  let x = null;
  for (const cand of [up, [0, 0, 1], [1, 0, 0]]) {
    const cn = norm(cand);
    if (cn === 0) continue;
    x = cross(mul(cand, 1 / cn), z);
    if (norm(x) > 1e-6) break;
  }
  x = mul(x, 1 / norm(x));
  const y = cross(z, x);
  return [x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]];
}

function fromFov(w, h, fovDeg) {
  const f = 0.5 * h / Math.tan((fovDeg * Math.PI / 180) / 2);
  return [f, f, w / 2, h / 2];
}

const srgb = (x) => (x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055);
const toU8 = (x) => Math.floor(Math.fround(Math.fround(Math.min(Math.max(x, 0), 1) * 255) + 0.5));

// ------------------------------------------------------------------------ the app
class App {
  constructor() {
    this.renderer = "webgl2";
    this.frames = 0;
    this.frameMs = 0;
    this.queue = Promise.resolve();
    this.t = 0;
    this.focus = {focus: "plane", aperture_radius: null, aperture_exponent: null};
    this.lookups = new Map();
    this.loadedFrame = -1;
    this.dirty = true;
    this.status = document.getElementById("status");
    this.canvas = document.getElementById("view");
    const size = (params.get("view") || "640x480").split("x").map(Number);
    this.canvas.width = size[0] || 640;
    this.canvas.height = size[1] || 480;
  }

  async init() {
    this.scene = await get("/api/scene");
    const dp = this.scene.default_pose;
    this.pose = {position: dp.position.slice(), rot: dp.rotation.slice(), fov: 40};
    this.focus.focus = this.scene.settings.has_depth ? "depth" : "plane";
    const why = await this._initGL();
    if (why) {
      this.renderer = "server";
      this.why = why;
    }
    await this._prepare();
    this._controls();
    this._loop();
  }

  async _initGL() {
    if (params.get("renderer") === "server") return "the server renderer was asked for";
    const canvas = document.createElement("canvas");
    const gl = canvas.getContext("webgl2", {antialias: false, depth: false, preserveDrawingBuffer: false});
    if (!gl) return "WebGL2 is not available";
    try {
      const [frag] = await Promise.all([get("/static/render.frag.glsl", {}, "text")]);
      this.gl = new GLRenderer(gl, frag, window.LFPLAY_GLSL_CONSTANTS);
      this.gl.setScene(this.scene);
    } catch (e) {
      return `WebGL2 cannot run the renderer (${e.message})`;
    }
    return null;
  }

  /** Player.render's settings for the current focus request (the same defaults). */
  settings() {
    const S = this.scene.settings;
    const f = this.focus;
    let mode = "plane", dist = S.focus_distance;
    if (f.focus === "depth") {
      if (!S.has_depth) throw new Error("focus='depth': this asset has no depth; use focus='plane' or a distance");
      mode = "depth";
    } else if (f.focus !== "plane") {
      dist = Number(f.focus);
      if (!(dist > 0 && Number.isFinite(dist))) throw new Error(`focus: expected 'depth', 'plane' or a distance, got ${f.focus}`);
    }
    let alpha = f.aperture_radius, s = f.aperture_exponent;
    if (mode === "depth" && alpha == null && s == null) {
      alpha = S.depth_aperture_radius;
      s = S.depth_aperture_exponent;
    }
    if (alpha == null) alpha = S.aperture_radius;
    if (s == null) s = S.aperture_exponent;
    let focus = dist;
    if (this.scene.kind === "sphere") {
      const R = this.scene.radius;
      focus = this.scene.facing === "in" ? Math.max(R - dist, 0.01 * R) : R + dist;
    }
    return {mode, focus, alpha, s, occlusion: true, search: mode === "depth" ? S.search || null : null};
  }

  frameIndex(t) {
    const n = this.scene.frames;
    if (n === 1) return 0;
    const i = Math.floor(t * this.scene.fps + 1e-9);
    return ((i % n) + n) % n;
  }

  /** Loads what the next draw needs: the lookup for its aperture, the tiles of its frame. */
  /** Whether the next frame comes from the server: no WebGL2 renderer, or depth mode on an
   *  asset whose depth search runs against depth proxies (not in the shader). */
  _onServer(st) {
    return this.renderer !== "webgl2" || (st.mode === "depth" && this.scene.settings.depth_from_proxies);
  }

  async _prepare() {
    const st = this.settings();
    if (this._onServer(st)) return;
    const key = this.scene.kind === "plane" ? 0 : st.alpha;
    if (!this.lookups.has(key)) this.lookups.set(key, await get("/api/lookup", {alpha: st.alpha}));
    this.gl.setLookup(this.lookups.get(key));
    const fi = this.frameIndex(this.t);
    const needDepth = st.mode === "depth";
    if (fi !== this.loadedFrame || (needDepth && !this.loadedDepth)) {
      const colour = await get(`/api/frame/${fi}/colour`, {}, "bytes");
      // depth only for depth mode (a focus-plane draw never reads it, as the Player never decodes it)
      const depth = needDepth ? new Float32Array(await get(`/api/frame/${fi}/depth`, {}, "bytes")) : null;
      this.gl.setFrame(this.scene.colour_dtype === "float32" ? new Float32Array(colour) : new Uint8Array(colour), depth);
      this.loadedFrame = fi;
      this.loadedDepth = depth !== null;
    }
  }

  _view(w, h) {
    const o = this.scene.origin, p = this.pose.position;
    return {origin: [p[0] - o[0], p[1] - o[1], p[2] - o[2]], rot: this.pose.rot, k: fromFov(w, h, this.pose.fov),
            width: w, height: h};
  }

  /** One frame at w x h: {width, height, data} (RGBA bytes, top row first, the asset's values). */
  async render(w, h) {
    const t0 = performance.now();
    let data;
    const onServer = this._onServer(this.settings());
    if (!onServer) {
      await this._prepare();
      const out = this.gl.draw(this._view(w, h), this.settings());
      extend(out.rgb, out.depth, out.cov, w, h, C);
      data = new Uint8ClampedArray(w * h * 4);
      for (let q = 0; q < w * h; q++) {
        data[4 * q] = toU8(out.rgb[3 * q]);
        data[4 * q + 1] = toU8(out.rgb[3 * q + 1]);
        data[4 * q + 2] = toU8(out.rgb[3 * q + 2]);
        data[4 * q + 3] = 255;
      }
    } else {
      const f = this.focus;
      const q = {px: this.pose.position[0], py: this.pose.position[1], pz: this.pose.position[2],
                 rot: this.pose.rot.join(","), w, h, fov: this.pose.fov, t: this.t,
                 focus: f.focus === "depth" || f.focus === "plane" ? f.focus : String(Number(f.focus))};
      if (f.aperture_radius != null) q.aperture = f.aperture_radius;
      if (f.aperture_exponent != null) q.exponent = f.aperture_exponent;
      data = new Uint8ClampedArray(await get("/render", q, "bytes"));
    }
    this.lastRenderer = onServer ? "server" : "webgl2";
    this.frameMs = performance.now() - t0;
    this.frames += 1;
    return {width: w, height: h, data};
  }

  enqueue(fn) {
    const p = this.queue.then(fn);
    this.queue = p.catch(() => {});
    return p;
  }

  // ------------------------------------------------------------------ on screen
  _loop() {
    const tick = () => {
      if (this.dirty) {
        this.dirty = false;
        this.enqueue(() => this._show()).catch((e) => this._say(`error: ${e.message}`));
      }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  async _show() {
    const w = this.canvas.width, h = this.canvas.height;
    const f = await this.render(w, h);
    if (this.scene.color_space === "linear") {
      for (let q = 0; q < w * h * 4; q++) if (q % 4 !== 3) f.data[q] = toU8(srgb(f.data[q] / 255));
    }
    this.canvas.getContext("2d").putImageData(new ImageData(f.data, w, h), 0, 0);
    this._say();
  }

  _say(extra) {
    const why = this.renderer === "webgl2" ? "depth proxies are searched on the server" : this.why;
    const r = (this.lastRenderer || this.renderer) === "webgl2" ? "WebGL2 (this browser's GPU)" : `server (Player.render: ${why})`;
    this.status.textContent = `renderer: ${r} | frame ${this.frameMs.toFixed(1)} ms | ${this.frames} frames`
      + (extra ? ` | ${extra}` : "");
    this.status.dataset.renderer = this.lastRenderer || this.renderer;
  }

  /** Drag: orbit about the focus point in front of the view; shift or right drag: pan; wheel: dolly. */
  _controls() {
    const c = this.canvas;
    let last = null;
    c.addEventListener("contextmenu", (e) => e.preventDefault());
    c.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY, e.shiftKey || e.button === 2]; c.setPointerCapture(e.pointerId); });
    c.addEventListener("pointerup", () => { last = null; });
    c.addEventListener("pointermove", (e) => {
      if (!last) return;
      const dx = e.clientX - last[0], dy = e.clientY - last[1];
      last = [e.clientX, e.clientY, last[2]];
      const R = this.pose.rot;
      const right = [R[0], R[3], R[6]], up = [R[1], R[4], R[7]], back = [R[2], R[5], R[8]];
      const dist = Math.max(this.scene.settings.focus_distance, 1e-3);
      const p = this.pose.position;
      if (last[2]) {
        const s = dist * 0.002;
        this.pose.position = add(p, add(mul(right, -dx * s), mul(up, dy * s)));
      } else {
        const target = sub(p, mul(back, dist));
        const a = -dx * 0.005, b = -dy * 0.005;
        // yaw about the asset's up, pitch about the view's right
        const rotAbout = (v, k, ang) => add(add(mul(v, Math.cos(ang)), mul(cross(k, v), Math.sin(ang))),
                                            mul(k, dot(k, v) * (1 - Math.cos(ang))));
        const wup = this.scene.up;
        let off = sub(p, target);
        off = rotAbout(off, wup, a);
        off = rotAbout(off, rotAbout(right, wup, a), b);
        this.pose.position = add(target, off);
        this.pose.rot = lookAt(this.pose.position, target, wup);
      }
      this.dirty = true;
    });
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const R = this.pose.rot;
      const back = [R[2], R[5], R[8]];
      this.pose.position = add(this.pose.position, mul(back, Math.sign(e.deltaY) * 0.05 * this.scene.settings.focus_distance));
      this.dirty = true;
    }, {passive: false});
  }
}

// --------------------------------------------------------------------- the API
const app = new App();
const ready = app.init();
ready.catch((e) => app._say(`error: ${e.message}`));

function rotationOf(r) {
  const flat = Array.isArray(r[0]) ? r.flat() : Array.from(r);
  if (flat.length !== 9 || !flat.every(Number.isFinite)) throw new Error("rotation: expected 9 numbers (3x3, row by row)");
  return flat;
}

window.lfplay = {
  ready,
  setPose(p) {
    const pos = p.position.map(Number);
    const rot = p.rotation ? rotationOf(p.rotation) : lookAt(pos, p.look_at.map(Number), (p.up || app.scene.up).map(Number));
    app.pose = {position: pos, rot, fov: p.fov_y_deg != null ? Number(p.fov_y_deg) : app.pose.fov};
    app.dirty = true;
  },
  setTime(t) { app.t = Number(t); app.dirty = true; },
  setFocus(f) {
    const next = {...app.focus};
    for (const k of ["focus", "aperture_radius", "aperture_exponent"]) if (k in f) next[k] = f[k];
    const prev = app.focus;
    app.focus = next;
    try { app.settings(); } catch (e) { app.focus = prev; throw e; }
    app.dirty = true;
  },
  frame({width, height}) {
    return ready.then(() => app.enqueue(() => app.render(width, height)));
  },
  stats() { return {renderer: app.lastRenderer || app.renderer, frame_ms: app.frameMs, frames: app.frames}; },
};
