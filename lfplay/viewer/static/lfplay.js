// The page: window.lfplay (the API the tests drive), the view on screen, its controls, the
// animated asset's clock, camera paths, the MP4 export and WebXR. The light field is drawn by
// GLRenderer (gl.js: WebGL2, the kernels' algorithm in a fragment shader) straight into the
// page's canvas (present(): the GPU fill and sRGB, no read-back per displayed frame); where
// the browser lacks WebGL2 or float render targets, frames come from the server's
// Player.render (/render) and the page says so.
//
// window.lfplay:
//   ready                     a promise, resolved once the first frame's data is loaded
//   setPose({position, look_at, up, fov_y_deg})   or {position, rotation (world_from_camera,
//                             9 numbers row by row or 3 rows)}; world coordinates
//   pose()                    {position, rotation, fov_y_deg} of the view on screen
//   setTime(t)                seconds (animated assets: frame floor(t * fps), looped; where the
//                             manifest has frames.loop_blend, the last loop_blend frames
//                             cross-fade into frame 0 as Player.render's do: loopWeight)
//   play(), pause(), playing()   the animated asset's clock (real time, looped over
//                             frames / fps seconds)
//   setFocus({focus, aperture_radius, aperture_exponent})   focus "plane", "depth" or a
//                             distance from the rig, as Player.render takes it; null: its default
//   focusAt(x, y)             the click-to-focus of canvas pixel (x, y), top-left origin: a
//                             promise of {distance (from the rig; null where nothing was
//                             captured), focus (the focus request now)}; depth mode stays depth
//                             mode (the distance becomes the focus plane's for the plane mode)
//   frame({width, height})    a promise of {width, height, data}: RGBA bytes, top row first, the
//                             values lfplay's PNG output writes for the same render (the exact
//                             fill of kernels/fill.py; the asset frame of the current time,
//                             waited for)
//   addKeyframe({t})          a keyframe at the current view (t: default the last + 1 s, 0 first)
//   clearPath(), savePath()   the path as the keyframe JSON `lfplay play --path` reads (an object)
//   loadPath(json)            a path from that JSON (an object or its text)
//   previewPath(t)            the view at path time t: the path's pose, asset time t - start (as
//                             `lfplay play` renders it)
//   exportMp4({width, height, fps, focus})   the path rendered on the server by `lfplay play`'s
//                             loop: a promise of {id, url} once done (progress on the page)
//   stats()                   {renderer: "webgl2" | "server" (what drew the last frame),
//                             decode: "browser" | "server" | null (who decodes the colour video;
//                             null: not a video asset, or the frames are drawn on the server),
//                             gops (GOPs the browser decoded), loop_weight (frame 0's now), frame_ms,
//                             frames, draws, presents, eyes: {left, right} (XR eye draws), xr,
//                             uncovered (share of the view with nothing captured), out_of_coverage}
//   enterVR(), exitVR()       the immersive-vr session (the "Enter VR" button)
//   xrEyes()                  a promise of the next XR frame's eyes, read back:
//                             [{eye, width, height, data (RGBA bytes, top row first)}]
//
// Animated video assets: where the colour is one H.264 stream and this browser's WebCodecs
// decodes it (video.js, PageVideo.unsupported), the page decodes the atlas video itself from
// the stored packets (/api/gop/K: a seek decodes from the keyframe at or before the frame) and
// fetches only the depth tiles; else (FFV1, H.265, AV1, grouped streams, no WebCodecs, a decode
// failure, or ?decode=server) each frame's colour comes decoded from the server
// (/api/frame/N/colour). Both give frame floor(t * fps), looped, as Player.render; the status
// line says which one runs.
//
// WebXR: each eye is drawn with its XR view's pose and projection matrix into the XR layer's
// viewport. The XR reference space ("local-floor", else "local") maps into the asset's world
// with 1 metre = XR_SCALE world units (default 1; ?xr_scale=S) and the world's up as XR's +y:
// the point HEAD_HEIGHT (1.6 m) above the XR origin is the asset's default viewpoint, XR's -z
// (forward) its view direction levelled to the horizontal, so a viewer standing at the origin
// sees the default view at head height and the captured volume in front of them.

import {GLRenderer} from "./gl.js";
import {extend} from "./fill.js";
import {CameraPath, matToQuat, quatToMat} from "./paths.js";
import {PageVideo} from "./video.js";

const C = window.LFPLAY_CONSTANTS;
const params = new URLSearchParams(location.search);
const token = params.get("token");
const HEAD_HEIGHT = 1.6;
const XR_SCALE = Number(params.get("xr_scale")) > 0 ? Number(params.get("xr_scale")) : 1.0;
const UNCOVERED_CUE = 0.5;   // share of coverage-0 pixels above which the page says the view left the capture
const CACHE_FRAMES = 8;      // asset frames kept in the page
const AHEAD = 3;             // frames fetched ahead while playing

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

async function post(path, body) {
  const r = await fetch(url(path), {method: "POST", credentials: "same-origin",
                                    headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status} ${(await r.text()).trim()}`);
  return r.json();
}

// ------------------------------------------------------------------ pose helpers
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.hypot(a[0], a[1], a[2]);
const unit = (a) => mul(a, 1 / norm(a));
const matmul3 = (A, B) => {  // row by row
  const out = new Array(9);
  for (let r = 0; r < 3; r++) for (let c = 0; c < 3; c++) out[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
  return out;
};
const apply3 = (R, v) => [R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
                          R[6] * v[0] + R[7] * v[1] + R[8] * v[2]];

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

/** Intrinsics [fx, fy, cx, cy] (rows from the top) of a GL projection matrix for a w x h viewport. */
function fromProjection(P, w, h) {
  return [P[0] * w / 2, P[5] * h / 2, (1 - P[8]) * w / 2, (1 + P[9]) * h / 2];
}

const toU8 = (x) => Math.floor(Math.fround(Math.fround(Math.min(Math.max(x, 0), 1) * 255) + 0.5));
const $ = (id) => document.getElementById(id);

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
    this.cache = new Map();      // asset frame -> promise of {colour, depth}
    this.loaded = {frame: -1, depth: false};
    this.dirty = true;
    this.playingSince = null;    // [performance.now(), t] while playing
    this.path = new CameraPath();
    this.eyes = {left: 0, right: 0, none: 0};
    this.uncoveredShare = 0;
    this.showCameras = true;
    this.xr = null;
    this.status = $("status");
    this.canvas = $("view");
    this.canvas2d = $("view2d");
    const size = (params.get("view") || "640x480").split("x").map(Number);
    for (const c of [this.canvas, this.canvas2d]) {
      c.width = size[0] || 640;
      c.height = size[1] || 480;
    }
  }

  async init() {
    this.scene = await get("/api/scene");
    const dp = this.scene.default_pose;
    this.pose = {position: dp.position.slice(), rot: dp.rotation.slice(), fov: 40};
    this.focus.focus = this.scene.settings.has_depth ? "depth" : "plane";
    this.planeDistance = this.scene.settings.focus_distance;
    const why = await this._initGL();
    if (why) {
      this.renderer = "server";
      this.why = why;
    }
    this._showCanvas(this.renderer === "webgl2");
    await this._initVideo();
    await this._prepare(true);
    this._controls();
    this._panel();
    this._loop();
    this._offerXR();
  }

  async _initGL() {
    if (params.get("renderer") === "server") return "the server renderer was asked for";
    const gl = this.canvas.getContext("webgl2", {antialias: false, depth: false, alpha: false,
                                                  preserveDrawingBuffer: false});
    if (!gl) return "WebGL2 is not available";
    try {
      const frag = await get("/static/render.frag.glsl", {}, "text");
      this.gl = new GLRenderer(gl, frag, window.LFPLAY_GLSL_CONSTANTS);
      this.gl.setScene(this.scene);
    } catch (e) {
      this.gl = null;
      return `WebGL2 cannot run the renderer (${e.message})`;
    }
    return null;
  }

  /** Who decodes the colour video (the module comment): this.video (a PageVideo) or null, and
   *  this.decodeWhy, why the server does. */
  async _initVideo() {
    this.video = null;
    this.decodeWhy = null;
    if (!this.scene.video && this.scene.frames === 1) return;
    if (this.renderer !== "webgl2") return;
    const why = params.get("decode") === "server" ? "the server decode was asked for" : await PageVideo.unsupported(this.scene.video);
    if (why) {
      this.decodeWhy = why;
      return;
    }
    const keys = this.scene.video.keys;
    let gop = 1;
    for (let q = 0; q < keys.length; q++) gop = Math.max(gop, (keys[q + 1] ?? this.scene.video.frames) - keys[q]);
    this.video = new PageVideo(this.scene, (k) => get(`/api/gop/${k}`, {}, "bytes"), Math.max(CACHE_FRAMES, gop + 1));
  }

  _showCanvas(gl) {
    this.canvas.style.display = gl ? "block" : "none";
    this.canvas2d.style.display = gl ? "none" : "block";
  }

  /** Player.render's settings for the current focus request (the same defaults). */
  settings(focusReq = this.focus) {
    const S = this.scene.settings;
    const f = focusReq;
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

  get duration() { return this.scene.frames / this.scene.fps; }

  frameIndex(t) {
    const n = this.scene.frames;
    if (n === 1) return 0;
    const i = Math.floor(t * this.scene.fps + 1e-9);
    return ((i % n) + n) % n;
  }

  /** Player.loop_weight: frame 0's weight in the view at t (0: none), rising linearly from the
   *  start of the last loop_blend frames to 1 at the wrap. */
  loopWeight(t) {
    const n = this.scene.frames, lb = this.scene.loop_blend || 0;
    if (n === 1 || !lb) return 0;
    const x = (((t * this.scene.fps) % n) + n) % n;
    const start = n - lb;
    return x < start ? 0 : Math.min(1, (x - start) / lb);
  }

  /** frame 0's weight where the view at t is the loop's fade (0: the frame alone). */
  _fade(t = this.t) {
    const w0 = this.loopWeight(t);
    return w0 > 0 && this.frameIndex(t) !== 0 ? w0 : 0;
  }

  /** Whether the next frame comes from the server: no WebGL2 renderer, or depth mode on an
   *  asset whose depth search runs against depth proxies (not in the shader). */
  _onServer(st) {
    return this.renderer !== "webgl2" || (st.mode === "depth" && this.scene.settings.depth_from_proxies);
  }

  /** Asset frame fi's tiles (colour, and depth where asked), fetched once and kept (the last
   *  CACHE_FRAMES). */
  _fetch(fi, needDepth) {
    const key = `${fi}/${needDepth ? 1 : 0}`;
    if (!this.cache.has(key)) {
      const p = (async () => {
        const [colour, depth] = await Promise.all([
          this._colour(fi),
          needDepth ? get(`/api/frame/${fi}/depth`, {}, "bytes") : Promise.resolve(null)]);
        return {colour: colour instanceof ArrayBuffer
          ? (this.scene.colour_dtype === "float32" ? new Float32Array(colour) : new Uint8Array(colour)) : colour,
                depth: depth ? new Float32Array(depth) : null, ready: true};
      })();
      p.catch(() => this.cache.delete(key));
      p.then((v) => { p.value = v; });
      this.cache.set(key, p);
      while (this.cache.size > CACHE_FRAMES) this.cache.delete(this.cache.keys().next().value);
    }
    return this.cache.get(key);
  }

  /** Frame fi's colour tiles: decoded here (this.video), else the server's bytes. A decode that
   *  fails here hands every later frame to the server's decode, and the page says why. */
  async _colour(fi) {
    if (this.video) {
      try {
        return await this.video.tiles(fi);
      } catch (e) {
        this.video = null;
        this.decodeWhy = `this browser's decode failed: ${e.message}`;
        this._say();
      }
    }
    return get(`/api/frame/${fi}/colour`, {}, "bytes");
  }

  /** Loads what the next draw needs: the lookup for its aperture, the tiles of its frame.
   *  exact: wait for the frame of the current time; else (display while playing) keep the
   *  loaded frame until the wanted one has arrived, and fetch the next few ahead. */
  async _prepare(exact) {
    const st = this.settings();
    if (this._onServer(st)) return;
    const key = this.scene.kind === "plane" ? 0 : st.alpha;
    if (!this.lookups.has(key)) this.lookups.set(key, await get("/api/lookup", {alpha: st.alpha}));
    if (this.gl.lookup !== this.lookups.get(key)) this.gl.setLookup(this.lookups.get(key));
    const fi = this.frameIndex(this.t);
    const needDepth = st.mode === "depth";
    if (this.playingSince && this.scene.frames > 1) {
      for (let a = 1; a <= AHEAD; a++) this._fetch((fi + a) % this.scene.frames, needDepth);
    }
    if (this._fade() > 0 && !(this.loadedFade && (!needDepth || this.loadedFade.depth))) {
      const d0 = await this._fetch(0, needDepth);  // the loop fade's frame 0, in slot 1
      this.gl.setFrame(d0.colour, d0.depth, 1);
      this.loadedFade = {depth: d0.depth !== null};
    }
    if (fi === this.loaded.frame && (!needDepth || this.loaded.depth)) return;
    const p = this._fetch(fi, needDepth);
    if (!exact && !p.value && this.loaded.frame >= 0 && (!needDepth || this.loaded.depth)) {
      p.then(() => { this.dirty = true; }, () => {});
      return;  // shown with the last loaded frame until this one arrives
    }
    const data = await p;
    this.gl.setFrame(data.colour, data.depth);
    this.loaded = {frame: fi, depth: data.depth !== null};
  }

  /** The exact view (the fill of kernels/fill.py) of the loaded frame at w x h: {rgb, depth,
   *  cov}; in the loop's fade, Player.render's mix of it and frame 0's after each one's fill. */
  _exact(view, st) {
    const one = (slot) => {
      this.gl.drawView(view, st, slot);
      const out = this.gl.read(view.width, view.height);
      extend(out.rgb, out.depth, out.cov, view.width, view.height, C);
      return out;
    };
    const a = one(0);
    const w0 = this._fade();
    if (!(w0 > 0) || this.loaded.frame === 0) return a;
    const b = one(1);
    const rgb = new Float32Array(a.rgb.length);
    // float32 arithmetic, as the kernels' (1 - w0) * rgb + w0 * rgb0
    const wa = Math.fround(1 - w0), wb = Math.fround(w0);
    for (let q = 0; q < rgb.length; q++) rgb[q] = Math.fround(Math.fround(wa * a.rgb[q]) + Math.fround(wb * b.rgb[q]));
    const keep = w0 >= 0.5 ? b : a;
    return {rgb, depth: keep.depth, cov: keep.cov};
  }

  _view(w, h, pose = this.pose) {
    const o = this.scene.origin, p = pose.position;
    return {origin: [p[0] - o[0], p[1] - o[1], p[2] - o[2]], rot: pose.rot, k: fromFov(w, h, pose.fov),
            width: w, height: h};
  }

  _serverQuery(w, h) {
    const f = this.focus;
    const q = {px: this.pose.position[0], py: this.pose.position[1], pz: this.pose.position[2],
               rot: this.pose.rot.join(","), w, h, fov: this.pose.fov, t: this.t,
               focus: f.focus === "depth" || f.focus === "plane" ? f.focus : String(Number(f.focus))};
    if (f.aperture_radius != null) q.aperture = f.aperture_radius;
    if (f.aperture_exponent != null) q.exponent = f.aperture_exponent;
    return q;
  }

  /** One exact frame at w x h: {width, height, data} (RGBA bytes, top row first, the asset's values). */
  async render(w, h) {
    const t0 = performance.now();
    let data;
    const onServer = this._onServer(this.settings());
    if (!onServer) {
      await this._prepare(true);
      const out = this._exact(this._view(w, h), this.settings());
      data = new Uint8ClampedArray(w * h * 4);
      for (let q = 0; q < w * h; q++) {
        data[4 * q] = toU8(out.rgb[3 * q]);
        data[4 * q + 1] = toU8(out.rgb[3 * q + 1]);
        data[4 * q + 2] = toU8(out.rgb[3 * q + 2]);
        data[4 * q + 3] = 255;
      }
      this.dirty = true;  // the screen's target was drawn over: draw it again
    } else {
      data = new Uint8ClampedArray(await get("/render", this._serverQuery(w, h), "bytes"));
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
    const tick = (now) => {
      if (this.playingSince) {
        const [t0, start] = this.playingSince;
        this._setClock(start + (now - t0) / 1000);
      }
      if (this.dirty && !this.xr && !this.busy) {
        this.dirty = false;
        this.busy = true;
        this.enqueue(() => this._show()).catch((e) => this._say(`error: ${e.message}`)).finally(() => { this.busy = false; });
      }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  _setClock(t) {
    const d = this.duration;
    const tt = this.scene.frames > 1 ? ((t % d) + d) % d : 0;
    if (this.frameIndex(tt) !== this.frameIndex(this.t)) this.dirty = true;
    this.t = tt;
    const slider = $("time");
    if (slider && document.activeElement !== slider) slider.value = String(this.t);
    const lab = $("time-label");
    if (lab) lab.textContent = `${this.t.toFixed(3)} s (frame ${this.frameIndex(this.t) + 1}/${this.scene.frames})`;
  }

  async _show() {
    const w = this.canvas.width, h = this.canvas.height;
    const st = this.settings();
    const t0 = performance.now();
    if (this._onServer(st)) {
      this._showCanvas(false);
      const data = new Uint8ClampedArray(await get("/render", this._serverQuery(w, h), "bytes"));
      if (this.scene.color_space === "linear") {
        const enc = (x) => (x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055);
        for (let q = 0; q < w * h * 4; q++) if (q % 4 !== 3) data[q] = toU8(enc(data[q] / 255));
      }
      this.canvas2d.getContext("2d").putImageData(new ImageData(data, w, h), 0, 0);
      this.lastRenderer = "server";
      this.frameMs = performance.now() - t0;
    } else {
      this._showCanvas(true);
      await this._prepare(false);
      const view = this._view(w, h);
      const w0 = this._fade();
      if (w0 > 0 && this.loaded.frame !== 0 && this.loadedFade) this.gl.drawLoopFade(view, st, w0);
      else this.gl.drawView(view, st);
      if (this.frames % 10 === 0 || !this.playingSince) this.uncoveredShare = this.gl.uncovered();
      this.gl.present(null, [0, 0, w, h], {srgb: this.scene.color_space === "linear",
                                            cameras: this.showCameras ? {pos: this.scene.cameras.pos, view} : null});
      this.lastRenderer = "webgl2";
      // the frame time: until the browser's next animation frame, by which the frame is on screen
      await new Promise((r) => requestAnimationFrame(r));
      this.frameMs = performance.now() - t0;
    }
    this.frames += 1;
    this._say();
  }

  _say(extra) {
    const cur = this.lastRenderer || this.renderer;
    const why = this.renderer === "webgl2" ? "depth proxies are searched on the server" : this.why;
    const r = cur === "webgl2" ? "WebGL2 (this browser's GPU)" : `server (Player.render: ${why})`;
    const cue = this.uncoveredShare > UNCOVERED_CUE
      ? ` | outside the captured volume: ${(100 * this.uncoveredShare).toFixed(0)}% of the view has no camera data` : "";
    const dec = this.decodeState();
    const video = dec === "browser" ? ` | colour: video decoded in this browser (WebCodecs ${this.scene.video.codec})`
      : dec === "server" ? ` | colour: decoded on the server (${this.decodeWhy})` : "";
    this.status.dataset.decode = dec || "";
    this.status.textContent = `renderer: ${r} | frame ${this.frameMs.toFixed(1)} ms | ${this.frames} frames${video}${cue}`
      + (this.xr ? " | in VR" : "") + (extra ? ` | ${extra}` : "");
    this.status.dataset.renderer = cur;
    this.status.classList.toggle("warn", Boolean(cue));
  }

  /** "browser" | "server" | null: who decodes the animated asset's colour (null: a static
   *  asset, or every frame drawn on the server). */
  decodeState() {
    if (this.renderer !== "webgl2" || (this.scene.frames === 1 && !this.scene.video)) return null;
    return this.video ? "browser" : "server";
  }

  // ------------------------------------------------------------------ focus by click
  /** The focus distance from the rig of world point p (relative to the rig origin). */
  _distanceOf(pRel) {
    if (this.scene.kind === "plane") {
      const n = this.gl.lookup.n;
      return -dot(n, pRel);
    }
    const r = norm(pRel), R = this.scene.radius;
    return this.scene.facing === "in" ? R - r : r - R;
  }

  /** Canvas pixel (x, y) from the top left: the captured depth there (depth-mode search, one
   *  pixel drawn) and the focus set at it; the focus mode stays (see window.lfplay.focusAt). */
  async focusAt(x, y) {
    const w = this.canvas.width, h = this.canvas.height;
    const j = Math.min(Math.max(Math.floor(x), 0), w - 1), i = Math.min(Math.max(Math.floor(y), 0), h - 1);
    let distance = null;
    if (this.renderer === "webgl2" && this.scene.settings.has_depth && !this.scene.settings.depth_from_proxies) {
      const keep = this.focus;
      const st = this.settings({...keep, focus: "depth"});
      await this._prepareDepth();
      const view = {...this._view(w, h), width: 1, height: 1, pix0: [j, i]};
      this.gl.drawView(view, st);
      const out = this.gl.read(1, 1);
      if (out.cov[0] > 0 && out.depth[0] > 0) {
        const k = view.k;
        const d = unit(apply3(view.rot, [(j + 0.5 - k[2]) / k[0], -(i + 0.5 - k[3]) / k[1], -1]));
        const p = add(view.origin, mul(d, out.depth[0]));
        distance = this._distanceOf(p);
      }
    }
    if (distance !== null && distance > 0) {
      this.planeDistance = distance;
      if (this.focus.focus !== "depth") this.focus = {...this.focus, focus: distance};
      this._syncPanel();
      this._say(`focus at ${distance.toFixed(3)} from the rig` + (this.focus.focus === "depth"
        ? " (depth mode keeps its per-pixel focus; the plane mode will use it)" : ""));
    } else {
      this._say(this.scene.settings.has_depth ? "nothing captured at that pixel" : "this asset has no depth to focus by");
    }
    this.dirty = true;
    return {distance: distance !== null && distance > 0 ? distance : null, focus: this.focus.focus};
  }

  async _prepareDepth() {
    const fi = this.frameIndex(this.t);
    if (this.loaded.frame === fi && this.loaded.depth) return;
    const data = await this._fetch(fi, true);
    this.gl.setFrame(data.colour, data.depth);
    this.loaded = {frame: fi, depth: true};
  }

  // ------------------------------------------------------------------ controls and panel
  /** Drag: orbit about the focus point in front of the view; shift or right drag: pan; wheel:
   *  dolly; a click (no drag): focus at the clicked depth. */
  _controls() {
    const c = $("stage");
    let last = null, moved = 0;
    c.addEventListener("contextmenu", (e) => e.preventDefault());
    c.addEventListener("pointerdown", (e) => {
      last = [e.clientX, e.clientY, e.shiftKey || e.button === 2];
      moved = 0;
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener("pointerup", (e) => {
      if (last && moved < 3 && e.button === 0) {
        const r = this.canvas.style.display === "none" ? this.canvas2d.getBoundingClientRect() : this.canvas.getBoundingClientRect();
        this.enqueue(() => this.focusAt((e.clientX - r.left) * this.canvas.width / r.width,
                                        (e.clientY - r.top) * this.canvas.height / r.height))
          .catch((err) => this._say(`error: ${err.message}`));
      }
      last = null;
    });
    c.addEventListener("pointermove", (e) => {
      if (!last) return;
      const dx = e.clientX - last[0], dy = e.clientY - last[1];
      moved += Math.abs(dx) + Math.abs(dy);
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

  _panel() {
    const S = this.scene;
    const mode = $("mode");
    if (!S.settings.has_depth) mode.querySelector("option[value=depth]").disabled = true;
    mode.addEventListener("change", () => {
      const focus = mode.value === "depth" ? "depth" : mode.value === "plane" ? "plane" : this.planeDistance;
      window.lfplay.setFocus({focus});
    });
    $("distance").addEventListener("change", (e) => {
      const d = Number(e.target.value);
      if (d > 0) {
        this.planeDistance = d;
        if (this.focus.focus !== "depth") window.lfplay.setFocus({focus: d});
      }
    });
    $("cameras").addEventListener("change", (e) => { this.showCameras = e.target.checked; this.dirty = true; });
    const time = $("time");
    time.max = String(Math.max(this.duration - 1e-6, 0));
    time.step = String(1 / S.fps / 4);
    time.disabled = S.frames === 1;
    $("play").disabled = S.frames === 1;
    time.addEventListener("input", () => { this.pause(); this._setClock(Number(time.value)); this.dirty = true; });
    $("play").addEventListener("click", () => (this.playingSince ? this.pause() : this.play()));
    $("add-key").addEventListener("click", () => { try { this.addKeyframe({}); } catch (e) { this._say(e.message); } });
    $("clear-path").addEventListener("click", () => this.clearPath());
    $("path-time").addEventListener("input", (e) => this.previewPath(Number(e.target.value)));
    $("save-path").addEventListener("click", () => {
      const blob = new Blob([JSON.stringify(this.path.toJSON(), null, 1)], {type: "application/json"});
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob);
      a.download = "path.json";
      a.click();
    });
    $("load-path").addEventListener("change", async (e) => {
      const f = e.target.files[0];
      if (f) try { this.loadPath(await f.text()); } catch (err) { this._say(err.message); }
    });
    $("export").addEventListener("click", () => this.exportMp4({}).catch((e) => this._say(`export: ${e.message}`)));
    this._syncPanel();
    this._setClock(this.t);
  }

  _syncPanel() {
    const f = this.focus.focus;
    $("mode").value = f === "depth" ? "depth" : f === "plane" ? "plane" : "distance";
    $("distance").value = (typeof f === "number" ? f : this.planeDistance).toFixed(3);
    $("play").textContent = this.playingSince ? "Pause" : "Play";
    const n = this.path.keys.length;
    $("path-info").textContent = n ? `${n} keyframes, ${this.path.start.toFixed(2)} to ${this.path.end.toFixed(2)} s` : "no keyframes";
    const pt = $("path-time");
    pt.min = String(this.path.start);
    pt.max = String(this.path.end);
    pt.step = "0.01";
    pt.disabled = n === 0;
    $("export").disabled = n === 0;
    $("save-path").disabled = n === 0;
  }

  play() {
    if (this.scene.frames === 1) return;
    this.playingSince = [performance.now(), this.t];
    this._syncPanel();
  }

  pause() {
    this.playingSince = null;
    this._syncPanel();
  }

  // ------------------------------------------------------------------ camera paths
  addKeyframe({t} = {}) {
    const tt = t != null ? Number(t) : (this.path.keys.length ? this.path.end + 1 : 0);
    this.path.add({t: tt, position: this.pose.position.slice(), rotation: this.pose.rot.slice()});
    this._syncPanel();
    return this.path.keys.length;
  }

  clearPath() {
    this.path = new CameraPath();
    this._syncPanel();
  }

  loadPath(json) {
    const obj = typeof json === "string" ? JSON.parse(json) : json;
    this.path = CameraPath.fromJSON(obj, this.scene.up, lookAt);
    this._syncPanel();
    this.previewPath(this.path.start);
    return this.path.keys.length;
  }

  previewPath(t) {
    const p = this.path.poseAt(Number(t));
    this.pose = {position: p.position, rot: p.rotation, fov: this.pose.fov};
    this.pause();
    this._setClock(Number(t) - this.path.start);
    this.t = this.scene.frames > 1 ? this.t : 0;
    this.dirty = true;
  }

  async exportMp4({width, height, fps, focus} = {}) {
    if (!this.path.keys.length) throw new Error("the path has no keyframes: add some first");
    const f = focus != null ? focus : this.focus.focus;
    const body = {path: this.path.toJSON(), width: width || this.canvas.width, height: height || this.canvas.height,
                  fov_y_deg: this.pose.fov, focus: f, fps: fps || this.scene.fps,
                  aperture_radius: this.focus.aperture_radius, aperture_exponent: this.focus.aperture_exponent};
    const job = await post("/api/export", body);
    const bar = $("export-progress"), link = $("export-link");
    link.style.display = "none";
    bar.style.display = "inline-block";
    for (;;) {
      const s = await get(`/api/export/${job.id}`);
      bar.max = s.total || 1;
      bar.value = s.done;
      if (s.state === "failed") throw new Error(s.error);
      if (s.state === "done") {
        const href = url(`/api/export/${job.id}/file`);
        link.href = href;
        link.style.display = "inline";
        return {id: job.id, url: href};
      }
      await new Promise((r) => setTimeout(r, 250));
    }
  }

  // ------------------------------------------------------------------ WebXR
  async _offerXR() {
    const btn = $("enter-vr");
    if (this.renderer !== "webgl2" || !navigator.xr) return;
    let ok = false;
    try { ok = await navigator.xr.isSessionSupported("immersive-vr"); } catch (e) { ok = false; }
    if (!ok) return;
    btn.style.display = "inline-block";
    btn.addEventListener("click", () => (this.xr ? this.exitVR() : this.enterVR()).catch((e) => this._say(`VR: ${e.message}`)));
  }

  /** world_from_xr: (rotation B row by row, translation A) per the module comment. */
  _xrBase() {
    const dp = this.scene.default_pose;
    const up = unit(this.scene.up);
    const R = dp.rotation;
    let fwd = [-R[2], -R[5], -R[8]];
    fwd = sub(fwd, mul(up, dot(fwd, up)));
    if (norm(fwd) < 1e-6) fwd = cross(up, [1, 0, 0]);
    fwd = unit(fwd);
    const right = unit(cross(fwd, up));
    const back = mul(fwd, -1);
    const B = [right[0], up[0], back[0], right[1], up[1], back[1], right[2], up[2], back[2]];
    const A = sub(dp.position, mul(apply3(B, [0, HEAD_HEIGHT, 0]), XR_SCALE));
    return {B, A};
  }

  async enterVR() {
    if (this.xr) return;
    const gl = this.gl.gl;
    const session = await navigator.xr.requestSession("immersive-vr", {optionalFeatures: ["local-floor"]});
    await gl.makeXRCompatible();
    session.updateRenderState({baseLayer: new XRWebGLLayer(session, gl, {antialias: false, depth: false})});
    let space;
    try { space = await session.requestReferenceSpace("local-floor"); } catch (e) { space = await session.requestReferenceSpace("local"); }
    this.xr = {session, space, base: this._xrBase(), frames: 0};
    $("enter-vr").textContent = "Exit VR";
    session.addEventListener("end", () => {
      this.xr = null;
      $("enter-vr").textContent = "Enter VR";
      this.dirty = true;
      this._say();
    });
    session.requestAnimationFrame((t, f) => this._xrFrame(t, f));
    this._say();
  }

  async exitVR() { if (this.xr) await this.xr.session.end(); }

  /** The next XR frame's eyes read back (for tests and screenshots). */
  xrEyes() {
    if (!this.xr) return Promise.reject(new Error("not in VR"));
    return new Promise((resolve) => { this.xr.capture = resolve; });
  }

  _xrFrame(time, frame) {
    const xr = this.xr;
    if (!xr) return;
    xr.session.requestAnimationFrame((t, f) => this._xrFrame(t, f));
    const t0 = performance.now();
    if (this.playingSince) this._setClock(this.playingSince[1] + (t0 - this.playingSince[0]) / 1000);
    const viewer = frame.getViewerPose(xr.space);
    const st = this.settings();
    if (!viewer || this._onServer(st)) return;
    const fi = this.frameIndex(this.t);
    if (fi !== this.loaded.frame || (st.mode === "depth" && !this.loaded.depth)) {
      if (!this.xrLoading) {
        this.xrLoading = true;
        this._prepare(true).finally(() => { this.xrLoading = false; });
      }
      if (this.loaded.frame < 0) return;
    }
    const layer = xr.session.renderState.baseLayer;
    const {B, A} = xr.base;
    const o = this.scene.origin;
    const eyes = [];
    for (const v of viewer.views) {
      const vp = layer.getViewport(v);
      const m = v.transform.matrix;  // column-major world(XR)_from_eye
      const Rx = [m[0], m[4], m[8], m[1], m[5], m[9], m[2], m[6], m[10]];
      const px = [m[12], m[13], m[14]];
      const pos = add(A, mul(apply3(B, px), XR_SCALE));
      const view = {origin: sub(pos, o), rot: matmul3(B, Rx), k: fromProjection(v.projectionMatrix, vp.width, vp.height),
                    width: vp.width, height: vp.height};
      const w0 = this._fade();
      if (w0 > 0 && this.loaded.frame !== 0 && this.loadedFade) this.gl.drawLoopFade(view, st, w0);
      else this.gl.drawView(view, st);
      if (xr.capture) {
        const out = this.gl.read(vp.width, vp.height);
        extend(out.rgb, out.depth, out.cov, vp.width, vp.height, C);
        const data = new Uint8ClampedArray(vp.width * vp.height * 4);
        for (let q = 0; q < vp.width * vp.height; q++) {
          for (let c = 0; c < 3; c++) data[4 * q + c] = toU8(out.rgb[3 * q + c]);
          data[4 * q + 3] = 255;
        }
        eyes.push({eye: v.eye, width: vp.width, height: vp.height, data, position: pos, rotation: view.rot});
      }
      this.gl.present(layer.framebuffer, [vp.x, vp.y, vp.width, vp.height], {srgb: this.scene.color_space === "linear"});
      this.eyes[v.eye in this.eyes ? v.eye : "none"] += 1;
    }
    xr.frames += 1;
    this.frames += 1;
    if (xr.frames % 30 === 1) this._say();
    this.lastRenderer = "webgl2";
    this.frameMs = performance.now() - t0;
    if (xr.capture) {
      const done = xr.capture;
      xr.capture = null;
      done(eyes);
    }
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
  pose() { return {position: app.pose.position.slice(), rotation: app.pose.rot.slice(), fov_y_deg: app.pose.fov}; },
  setTime(t) { app._setClock(Number(t)); app.t = app.scene.frames > 1 ? app.t : Number(t); app.dirty = true; },
  play() { app.play(); },
  pause() { app.pause(); },
  playing() { return Boolean(app.playingSince); },
  setFocus(f) {
    const next = {...app.focus};
    for (const k of ["focus", "aperture_radius", "aperture_exponent"]) if (k in f) next[k] = f[k];
    const prev = app.focus;
    app.focus = next;
    try { app.settings(); } catch (e) { app.focus = prev; throw e; }
    if (typeof next.focus === "number") app.planeDistance = next.focus;
    if (document.getElementById("mode")) app._syncPanel();
    app.dirty = true;
  },
  focusAt(x, y) { return ready.then(() => app.enqueue(() => app.focusAt(x, y))); },
  frame({width, height}) {
    return ready.then(() => app.enqueue(() => app.render(width, height)));
  },
  addKeyframe(k = {}) { return app.addKeyframe(k); },
  clearPath() { app.clearPath(); },
  savePath() { return app.path.toJSON(); },
  loadPath(json) { return app.loadPath(json); },
  previewPath(t) { app.previewPath(t); },
  exportMp4(opts = {}) { return app.exportMp4(opts); },
  enterVR() { return app.enterVR(); },
  exitVR() { return app.exitVR(); },
  xrEyes() { return app.xrEyes(); },
  stats() {
    return {renderer: app.lastRenderer || app.renderer, decode: app.decodeState(), gops: app.video ? app.video.decodedGops : 0,
            decode_why: app.decodeWhy, loop_weight: app.loopWeight(app.t), frame_ms: app.frameMs, frames: app.frames,
            draws: app.gl ? app.gl.draws : 0, presents: app.gl ? app.gl.presents : 0,
            eyes: {left: app.eyes.left, right: app.eyes.right}, xr: Boolean(app.xr),
            uncovered: app.uncoveredShare, out_of_coverage: app.uncoveredShare > UNCOVERED_CUE};
  },
  // colour(i): a promise of frame i's colour tiles as the page draws them (decoded here or fetched)
  _internals: {matToQuat, quatToMat, colour: (i) => ready.then(() => app._colour(Number(i)))},
};
